# The paper's experiment flown on the vehicle's own eyes: scenarios/default.yaml (the room,
# the operator's four periods, the camera's map) with the monocular visual odometry fused with
# the IMU in the EKF as the pose source, in place of the external motion-capture tracker (no
# external tracker at all: the map, the target and the stop come from the camera alone).
# Run: hapticnav simulate scenarios/vision_only.yaml (docs/odometry.md#vision-only).
# Known limits: the map's scale error left by the take-off's fit against the IMU (within
# 0.8 % on five seeds) and the map's drift over the flight; how each of five seeds ends (four,
# the shipped one among them, meet every target; the fifth stops 4 mm inside the stop's
# bound) is measured in docs/odometry.md#vision-only and docs/benchmarks.md#bench_scenarios.
duration_s: 50.0
random_seed: 0
# The paper's Fig. 9 loop: the scripted operator steers the virtual slave through the haptic
# master; the field of the map the camera builds acts on the virtual slave and is felt at the
# hand; the EKF (IMU + VO pose) is the vehicle's feedback.
reference_source: teleoperation
# The map the vision force reads: perception (the camera's map, the paper's system) or
# ground_truth (the oracle: the obstacles voxelised; --set map_source=ground_truth).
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
# The paper's four periods (Experiments; Figs. 10-12). Hand targets p_des are in the master's
# workspace frame (aligned with W), m; the master maps them to v* = alpha p_m with
# alpha = 12.5 1/s (1 m/s over the 80 mm workspace), so 0.02 m asks for 0.25 m/s. The camera
# looks along +x (yaw held at 0): the inspection flies sideways in front of the obstacles.
operator:
  segments:
    # Take-off to about 1.2 m (before the inspection).
    - {t_start_s: 0.5, t_end_s: 4.0, hand_on: true, haptic_on: true,
       p_des_start_m: [0.0, 0.0, 0.026], p_des_end_m: [0.0, 0.0, 0.026]}
    # Period 1 (4-29.5 s): shared inspection with haptic feedback on: -y, +x towards the box,
    # a long +y pass in front of both obstacles (parallax for the map), a slow +x.
    - {t_start_s: 4.0, t_end_s: 9.0, hand_on: true, haptic_on: true,
       p_des_start_m: [0.0, -0.024, 0.0], p_des_end_m: [0.0, -0.024, 0.0]}
    - {t_start_s: 9.0, t_end_s: 15.0, hand_on: true, haptic_on: true,
       p_des_start_m: [0.024, 0.0, 0.0], p_des_end_m: [0.024, 0.0, 0.0]}
    - {t_start_s: 15.0, t_end_s: 25.0, hand_on: true, haptic_on: true,
       p_des_start_m: [0.0, 0.028, 0.0], p_des_end_m: [0.0, 0.028, 0.0]}
    - {t_start_s: 25.0, t_end_s: 29.5, hand_on: true, haptic_on: true,
       p_des_start_m: [0.012, 0.0, 0.0], p_des_end_m: [0.012, 0.0, 0.0]}
    # Period 2 (29.5-33 s): hover, hands off, haptic off; the field still acts (the vehicle is
    # about 5.8 m from the target, outside its attractive area).
    - {t_start_s: 29.5, t_end_s: 33.0, hand_on: false, haptic_on: false,
       p_des_start_m: [0.0, 0.0, 0.0], p_des_end_m: [0.0, 0.0, 0.0]}
    # Period 3 (33-40.5 s): piloted towards the cylinder (within the repulsion threshold at the
    # end) and into the target's attractive area (about 4 m from the target at 40.5 s): the
    # operator goes on piloting while the target's pull is under 0.5 N (a fifth of its gain),
    # for at most 3 s more.
    - {t_start_s: 33.0, t_end_s: 40.5, hand_on: true, haptic_on: true,
       p_des_start_m: [0.0168, -0.0157, 0.0], p_des_end_m: [0.0168, -0.0157, 0.0],
       until_pull_N: 0.5, max_extension_s: 3.0}
    # Period 4 (40.5-50 s): no human input (no segment): the field alone brings the vehicle to
    # the target, around the cylinder (x stops growing and y grows at about 42-43 s), and stops
    # it at the safety distance (0.5 m).
# The forward camera (paper, Camera Model / Experiments): 752 x 480 px, 71 x 49 deg, 30 Hz.
camera:
  rate_hz: 30.0
  # The image of each capture instant t_k is there 18 ms later (gl: rendered meanwhile in a
  # worker process; 0: at t_k, in the simulation's thread), and the perception's results
  # 1 ms + 12 ms after that (processed meanwhile in a worker process; 0: at once, in the
  # simulation's thread). The results are those of the one-thread loop, later; the 31 ms fit
  # in the period (a faster camera needs shorter delays: the error says how much).
  render_delay_s: 0.018
  perception_delay_s: 0.012
  # Render engine: gl (hapticnav.render, the lean OpenGL engine) or vtk (Drake's
  # RenderEngineVtk, the reference; the same images within tests/render's tolerances).
  renderer: gl
  width_px: 752
  height_px: 480
# The perception pipeline (map_source: perception); every other field: hapticnav/perception/.
perception:
  keyframes:
    baseline_min_m: 0.15  # paper: pairs 15-20 cm apart
  occupancy:
    cube_size_m: 0.1  # paper: 10 cm cubes
# The Meshcat scene (hapticnav/viz/): every run is recorded and saved as meshcat.html in the run
# folder (record: false to skip; hapticnav simulate --meshcat serves it live).
viewer:
  record: true
  rate_hz: 10.0
# The IMU on the body (Drake Accelerometer + Gyroscope + MEMS noise; EuRoC ADIS16448 values,
# every field: hapticnav/odometry/params.py).
imu:
  rate_hz: 500.0
# The odometry EKF (IMU + pose): the pose source is the monocular VO on the camera's images
# (hapticnav/odometry/vo.py); the controller, vision force and perception read the EKF's
# estimate, as with the tracker.
odometry:
  pose_source: visual_odometry
  feedback: estimate
