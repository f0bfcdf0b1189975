# hapticnav default scenario: the paper's indoor room (Carloni et al. 2013, "Experiments").
# A 9 x 7 m capture area (3 m high), two textured obstacles (a box and a vertical cylinder) and
# the target image on the +x wall. Every field not written here takes its default from
# hapticnav/scenario.py (the paper's numbers where the paper gives them).
duration_s: 50.0
random_seed: 0
reference_source: scripted
room:
  size_m: [9.0, 7.0, 3.0]
obstacles:
  - name: box_obstacle
    shape: box
    size_m: [0.8, 0.8, 2.0]
    position_m: [0.0, -1.5, 1.0]
    texture: package://hapticnav/models/textures/box_obstacle.png
    color_rgba: [0.85, 0.45, 0.15, 1.0]
  - name: cylinder
    shape: cylinder
    radius_m: 0.3
    length_m: 2.4
    position_m: [1.8, 0.6, 1.2]
    texture: package://hapticnav/models/textures/cylinder_obstacle.png
    color_rgba: [0.2, 0.55, 0.85, 1.0]
target:
  enabled: true
  image: package://hapticnav/models/textures/target.png
  position_m: [4.49, 0.4, 1.2]
  rpy_deg: [0.0, 0.0, 180.0]
  size_m: [0.6, 0.6]
vehicle:
  initial_position_m: [-3.5, 0.0, 0.1]
