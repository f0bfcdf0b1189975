# hapticnav live scenario: the paper's indoor room for a person in the loop
# (hapticnav teleop scenarios/live.yaml [--input keyboard|gamepad|udp:PORT]).
# The same room, vehicle, master, channel, passivity, odometry and perception as
# scenarios/default.yaml; what differs is what real time needs on a CPU-only machine:
# - no scripted operator: the person at the page (or the device) is the operator;
# - the camera at the paper's 752 x 480 px but 2 Hz, a fifteenth of its 30 Hz: rendering and
#   perceiving every frame at 30 Hz costs more CPU time than two cores have in real time
#   (docs/camera.md, "What the closed loop costs"); at 2 Hz a flight can keep real time on
#   two cores (benchmarks/bench_live_session.py; docs/teleop.md, "Fly it yourself"). The map
#   is built from the images, as in the paper, and at the paper's image size the target is
#   identified on the way to it.
#   --set map_source=ground_truth flies on the oracle map (the obstacles voxelised, no camera)
#   with the most real-time margin.
# duration_s only bounds hapticnav simulate on this file; hapticnav teleop runs until Ctrl-C
# (or --duration).
duration_s: 60.0
random_seed: 0
reference_source: teleoperation
map_source: perception
room:
  size_m: [9.0, 7.0, 3.0]
obstacles:
  - !Box
    name: box_obstacle
    size_m: [0.8, 0.8, 2.0]
    position_m: [0.0, -1.5, 1.0]
    texture: package://hapticnav/models/textures/box_obstacle.png
    color_rgba: [0.85, 0.45, 0.15, 1.0]
  - !Cylinder
    name: cylinder
    radius_m: 0.3
    length_m: 2.4
    position_m: [2.0, 0.25, 1.2]
    texture: package://hapticnav/models/textures/cylinder_obstacle.png
    color_rgba: [0.2, 0.55, 0.85, 1.0]
target:
  enabled: true
  image: package://hapticnav/models/textures/target.png
  position_m: [4.49, 0.7, 1.2]
  rpy_deg: [0.0, 0.0, 180.0]
  size_m: [1.0, 1.0]
vehicle:
  initial_position_m: [-3.5, 0.0, 0.1]
# No schedule: the live operator's controls, or nobody (hands off) under hapticnav simulate.
operator:
  segments: []
# The forward camera: the paper's image at a tenth of its rate (see the top of this file).
camera:
  rate_hz: 2.0
  renderer: gl
  # Perceived in a worker process beside the control loop, each frame's results published
  # 25 ms after its capture (+ 1 ms): the same results as in the simulation's thread (0).
  perception_delay_s: 0.025
  width_px: 752
  height_px: 480
# The perception pipeline, as in scenarios/default.yaml (the oracle map uses its cube size), but
# the target searched on every 3rd frame, the full frame at each search, and the map updated
# on every frame: at 2 Hz the costs are no concern, the rates are (a frame is ~15 cm of flight,
# more than the map's 5 cm same-viewpoint guard).
perception:
  target_every_n_frames: 3
  target_full_frame_every_n_searches: 1
  map_every_n_frames: 1
  keyframes:
    baseline_min_m: 0.15  # paper: pairs 15-20 cm apart
  occupancy:
    cube_size_m: 0.1  # paper: 10 cm cubes
# The page: recorded and saved as meshcat.html in the run folder, drawn live at 10 Hz.
viewer:
  record: true
  rate_hz: 10.0
imu:
  rate_hz: 500.0
odometry:
  pose_source: mocap
  feedback: estimate
