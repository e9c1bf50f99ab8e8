# Evaluation layout resembling the real-robot arena: one 4 x 3 m room with boxes, which no robot
# trained in. All robots share it, so they see each other in their scans and can collide.
# Lengths in metres, angles in degrees; origin at the inner lower-left corner.
name: eval_real_4x3
description: the real-robot arena, 4x3 m with boxes, shared by all robots
wall_thickness: 0.05
obstacle_height: 0.3
arenas:
  - name: real_arena
    size: [4.0, 3.0]
    obstacles:
      - {center: [1.2, 0.9], size: [0.4, 0.3], label: box}
      - {center: [2.0, 2.1], size: [0.35, 0.35], yaw_deg: 20.0, label: box}
      - {center: [2.9, 1.0], size: [0.3, 0.5], label: box}
