<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fl_swarm_aggregator</name>
  <version>0.1.0</version>
  <description>Server side of fl-swarm: weight averaging (FedAvg and soft update), shared memory and shared network, communication budget, and the aggregator node.</description>
  <maintainer email="fl-swarm@example.org">fl-swarm developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>fl_swarm_msgs_py</exec_depend>
  <exec_depend>fl_swarm_agent</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-safetensors</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
