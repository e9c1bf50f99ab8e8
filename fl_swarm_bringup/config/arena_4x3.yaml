# localiser_node for the real 4 x 3 m arena (the one fl_swarm_sim's eval_real_4x3 layout
# resembles), four Turtlebot2 robots, 12-bit WhyCode markers (hamming 3: IDs 1-16):
#
#   ros2 launch fl_swarm_bringup camera.launch.py
#
# or, without launch:
#
#   ros2 run whycode_localiser localiser_node --ros-args \
#     --params-file $(ros2 pkg prefix --share fl_swarm_bringup)/config/arena_4x3.yaml
#
# Camera topics are fixed names (fl_swarm_msgs_py.topics): /overhead_camera/image_raw and
# /overhead_camera/camera_info. Start the camera driver in namespace /overhead_camera, or remap:
# -r /overhead_camera/image_raw:=/<driver>/image_raw -r /overhead_camera/camera_info:=...
# Print the markers with generate_markers (docs/localiser.md).
# fl_swarm_bringup/test/test_arena_profile.py starts the node with this file.
/**:
  ros__parameters:
    marker_diameter: 0.12       # the black disc [m]; printed on a 154 mm sheet (9/7 x disc)
    bits: 12
    hamming: 3
    arena_size: [4.0, 3.0]      # x along the 4 m wall, y along the 3 m wall [m]
    # Corner marker centres define the frame: at (0,0) (4,0) (4,3) (0,3), the walls' inner
    # corners as in eval_real_4x3. Markers that must sit inset make arena_size the distance
    # between their centres, and the frame (and every goal) moves with them.
    corner_ids: [1, 2, 3, 4]
    corner_height: 0.0
    # One marker per robot, flat, centred over the robot's axis (on a plate above the RPLidar),
    # the sheet's 3 o'clock direction (where bit 0 starts: the yaw the localiser publishes)
    # towards the robot's front. Not 9, 13 or 14: a mirrored print of corner 2, 3 or 4 reads as
    # those (14 through one-bit correction); nor 11 with 12. mirror_pairs: reject refuses them.
    robot_ids: [0, 1, 2, 3]
    robot_marker_ids: [5, 6, 7, 8]
    mirror_pairs: reject
    default_height: 0.5         # height of the robot markers above the floor [m]: measure yours
    expected_markers: -1        # corners + robots
