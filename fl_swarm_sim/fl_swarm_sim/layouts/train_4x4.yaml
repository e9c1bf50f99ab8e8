# The paper's training layout: one 4 x 4 m room per robot, each with a different obstacle
# configuration, so that every robot of a 4-robot swarm learns under different conditions.
# Robot i trains in arena i % 4; the rooms are far apart in one world and never see each other.
# Lengths in metres, angles in degrees; each room's frame has its origin at the inner
# lower-left corner.
name: train_4x4
description: four 4x4 m rooms with different walls and boxes, one per robot
wall_thickness: 0.05
obstacle_height: 0.3
arenas:
  - name: room_sparse
    size: [4.0, 4.0]
    obstacles:
      - {center: [1.0, 1.0], size: [0.4, 0.4], label: box}
      - {center: [3.0, 2.8], size: [0.5, 0.3], label: box}
      - {center: [1.6, 3.0], size: [0.3, 0.3], yaw_deg: 30.0, label: box}
  - name: room_divider
    size: [4.0, 4.0]
    obstacles:
      - {center: [1.3, 2.0], size: [2.6, 0.1], label: wall}
      - {center: [3.0, 1.0], size: [0.4, 0.4], label: box}
      - {center: [2.2, 3.2], size: [0.3, 0.5], yaw_deg: -20.0, label: box}
  - name: room_cluttered
    size: [4.0, 4.0]
    obstacles:
      - {center: [0.9, 0.9], size: [0.3, 0.3], label: box}
      - {center: [2.0, 1.3], size: [0.3, 0.3], yaw_deg: 45.0, label: box}
      - {center: [3.1, 0.8], size: [0.3, 0.4], label: box}
      - {center: [1.2, 2.6], size: [0.4, 0.3], yaw_deg: 15.0, label: box}
      - {center: [2.6, 2.4], size: [0.3, 0.3], label: box}
      - {center: [3.2, 3.3], size: [0.3, 0.3], yaw_deg: 60.0, label: box}
  - name: room_corridor
    size: [4.0, 4.0]
    obstacles:
      - {center: [2.0, 1.2], size: [0.1, 1.6], label: wall}
      - {center: [1.0, 3.0], size: [1.6, 0.1], label: wall}
      - {center: [3.1, 2.9], size: [0.5, 0.5], yaw_deg: 45.0, label: box}
