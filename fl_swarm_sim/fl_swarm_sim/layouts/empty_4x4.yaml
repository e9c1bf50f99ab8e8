# A bare 4 x 4 m room without obstacles: for debugging controllers and for sanity checks.
name: empty_4x4
description: one empty 4x4 m room, shared by all robots
arenas:
  - name: empty_room
    size: [4.0, 4.0]
