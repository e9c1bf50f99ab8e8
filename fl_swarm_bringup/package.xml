<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fl_swarm_bringup</name>
  <version>0.1.0</version>
  <description>How fl-swarm is started: the fl-swarm CLI (train in process or through the ROS graph, evaluate, compare, the paper's experiment), launch files for the simulated swarm, gymnasium and PettingZoo environments of the arena, MCAP recordings of evaluations, one robot, the camera PC and the server, and the YAML profiles they pass.</description>
  <maintainer email="fl-swarm@example.org">fl-swarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- the recorder node's raw subscriptions: their message types -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>fl_swarm_msgs_py</exec_depend>
  <exec_depend>fl_swarm_sim</exec_depend>
  <exec_depend>fl_swarm_agent</exec_depend>
  <exec_depend>fl_swarm_aggregator</exec_depend>
  <exec_depend>whycode_localiser</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-safetensors</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-imageio</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- The gymnasium and PettingZoo environments (fl_swarm_bringup.gym_env, .pettingzoo_env);
       no rosdep rule resolves them on noble: pip installs the pinned ones (requirements.txt). -->
  <exec_depend>python3-gymnasium</exec_depend>
  <exec_depend>python3-pettingzoo</exec_depend>
  <!-- MCAP recordings (fl_swarm_bringup.recording); pip-installed at the pins like the above. -->
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-ray</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
