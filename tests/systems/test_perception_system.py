"""The ``perception`` block in short camera flights with ground-truth poses.

Each flight is a minimum-jerk line at constant yaw flown by the low-level controller, the
camera at 30 Hz, the perception block on its images (render ~25 ms per frame, so flights are
kept to 1.5-2.5 simulated seconds and shared through module fixtures).
"""

import numpy as np
import pytest
from perception_flight import fly, target_gray
from pydrake.math import RigidTransform
from pydrake.systems.sensors import ImageRgba8U

from hapticnav.analysis.map import target_error_m
from hapticnav.common.run_schema import PERCEPTION_DIAGNOSTICS_LABELS, TARGET_ESTIMATE_LABELS
from hapticnav.perception.camera_model import CameraParams
from hapticnav.perception.groundtruth import map_precision_recall
from hapticnav.perception.occupancy import CubeState, OccupancyMap
from hapticnav.perception.params import PerceptionParams
from hapticnav.systems.perception import Perception
from hapticnav.world.geometry import true_surface_keys

# 1.2 m in front of the box obstacle's -x face (box: centre [0, -1.5], 0.8 x 0.8 x 2 m), flying
# along +y across it at up to ~1 m/s.
BOX_START = [-1.6, -2.3, 1.0]
BOX_END = [-1.6, -0.7, 1.0]
# 2.1 m in front of the target plate on the +x wall (centre [4.49, 0.4, 1.2]), flying along +y.
TARGET_START = [2.4, 0.0, 1.2]
TARGET_END = [2.4, 0.8, 1.2]


@pytest.fixture(scope="module")
def box_flight():
    from hapticnav.config.scenario import load_scenario

    scenario = load_scenario(overrides=[f"vehicle.initial_position_m={BOX_START}"])
    return scenario, fly(scenario, BOX_START, BOX_END, 2.5, target_image=target_gray(scenario))


def _diagnostics(flight, label):
    log = flight.diagnostics_log.FindLog(flight.context)
    return log.data()[PERCEPTION_DIAGNOSTICS_LABELS.index(label)]


def test_flight_past_the_box_maps_its_surface(box_flight):
    scenario, flight = box_flight
    occupancy = flight.output("map")
    assert isinstance(occupancy, OccupancyMap)
    n_obstacle = occupancy.counts()[CubeState.OBSTACLE]
    # The box's 0.8 x 2 m front face is 8 x 20 cubes; most of it is seen.
    assert n_obstacle >= 80, occupancy.counts()
    precision, _ = map_precision_recall(occupancy, true_surface_keys(scenario, 0.1))
    assert precision >= 0.9
    # The OBSTACLE cubes lie on the face the camera looked at (x = -0.4 m).
    centers = occupancy.centers(CubeState.OBSTACLE)
    assert np.median(np.abs(centers[:, 0] + 0.4)) < 0.1
    # The output is a copy carrying the pipeline's version number.
    pipeline = flight.pipeline()
    assert occupancy is not pipeline.map and occupancy.version == pipeline.map.version
    assert _diagnostics(flight, "map_updated").sum() > 30 / scenario.perception.map_every_n_frames


def test_image_and_pose_are_sampled_at_the_same_instant(box_flight):
    """Each keyframe's image is re-rendered from its pose: identical to the pixel, also for the
    frames captured at an instant of the plant's 1 kHz step (every third at 30 Hz, where a
    discrete update would read the state after the step, 1 ms later: checked), while the pose
    of one camera period earlier (the naive pairing) gives a visibly shifted image."""
    _, flight = box_flight
    keyframes = list(flight.pipeline().keyframes)[-6:]
    on_step = [abs(k.time_s * 1e3 - round(k.time_s * 1e3)) < 1e-6 for k in keyframes]
    assert sum(on_step) >= 2
    X_CB = flight.perception.X_BC.inverse()
    log = flight.state_log.FindLog(flight.context)
    times, positions = log.sample_times(), log.data()[4:7].T
    for previous, keyframe in zip(keyframes[:-1], keyframes[1:], strict=True):
        X_WB = RigidTransform(keyframe.X_WC) @ X_CB
        same = flight.render_gray(X_WB).astype(float)
        error_same = np.mean(np.abs(same - keyframe.gray))
        X_WB_previous = RigidTransform(previous.X_WC) @ X_CB
        shifted = flight.render_gray(X_WB_previous).astype(float)
        error_previous = np.mean(np.abs(shifted - keyframe.gray))
        assert error_same == 0.0, (keyframe.time_s, error_same)
        assert error_previous > 5.0 * max(error_same, 0.5), (error_same, error_previous)
        # The pose is the plant's at the image time: the logged trajectory (1 kHz; a publish at
        # t logs the post-update state, i.e. the pre-update state of t + 1 ms) passes through
        # it within 2 ms of the keyframe time.
        distance = np.linalg.norm(positions - X_WB.translation(), axis=1)
        best = int(np.argmin(distance))
        assert distance[best] < 1e-9
        assert abs(times[best] - keyframe.time_s) < 2e-3
    # The pose time and image time reported per frame coincide, at the camera's sample times.
    image_time = _diagnostics(flight, "image_time_s")
    np.testing.assert_array_equal(image_time, _diagnostics(flight, "pose_time_s"))
    frames = image_time[image_time > 0]
    np.testing.assert_allclose(frames * 30.0, np.round(frames * 30.0), atol=1e-6)


def test_no_target_is_identified_in_a_room_without_one():
    from hapticnav.config.scenario import load_scenario

    scenario = load_scenario(
        overrides=[f"vehicle.initial_position_m={TARGET_START}", "target.enabled=false"]
    )
    flight = fly(scenario, TARGET_START, TARGET_END, 1.5, target_image=target_gray(scenario))
    estimate = flight.output("target_estimate")
    assert estimate[TARGET_ESTIMATE_LABELS.index("valid")] == 0.0
    assert _diagnostics(flight, "target_detected").max() == 0.0
    assert flight.output("map").counts()[CubeState.TARGET] == 0
    assert np.isnan(target_error_m(estimate, scenario))


def test_target_is_localised_when_flown_in_front_of_it():
    from hapticnav.config.scenario import load_scenario

    scenario = load_scenario(overrides=[f"vehicle.initial_position_m={TARGET_START}"])
    flight = fly(scenario, TARGET_START, TARGET_END, 2.0, target_image=target_gray(scenario))
    estimate = flight.output("target_estimate")
    assert estimate[3] == 1.0 and estimate[4] >= 5
    assert target_error_m(estimate, scenario) < 0.05
    occupancy = flight.output("map")
    assert occupancy.counts()[CubeState.TARGET] == 1
    assert occupancy.counts()[CubeState.IGNORED] > 0
    # The search runs on every n-th frame (perception.target_every_n_frames), the full frame
    # on every other of them (target_full_frame_every_n_searches), on a window around the
    # target once it was found (target_roi_margin), and finds it there.
    searched = _diagnostics(flight, "target_searched")
    windowed = _diagnostics(flight, "target_roi")
    detected = _diagnostics(flight, "target_detected")
    frames = _diagnostics(flight, "frames")
    new_frame = np.diff(frames, prepend=0.0) > 0  # the log samples faster than the camera
    n = new_frame.sum()
    every = scenario.perception.target_every_n_frames
    full_every = scenario.perception.target_full_frame_every_n_searches
    assert n / (every * full_every) - 2 <= searched[new_frame].sum() <= n / every + 2
    # (Two windows: the approach's target outgrows a window, TARGET_ROI_MAX_SHARE of the image,
    # from the 5th search frame on, and the later searches take the full frame.)
    assert windowed[new_frame].sum() >= 2
    assert np.all(searched[windowed > 0] == 1.0)
    assert detected[new_frame & (windowed > 0)].mean() > 0.8


def test_a_background_perception_publishes_the_same_results_later():
    """``publish_delay_s`` > 0 runs the pipeline in a worker process: every output is the
    synchronous block's, published that much later (here 20 ms after the 1 ms start)."""
    from hapticnav.config.scenario import load_scenario

    scenario = load_scenario(overrides=[f"vehicle.initial_position_m={TARGET_START}"])
    image = target_gray(scenario)
    # A full-frame search at each search frame: enough rays in 1.5 s for a target estimate.
    params = PerceptionParams(target_full_frame_every_n_searches=1)
    flights = [
        fly(
            scenario,
            TARGET_START,
            TARGET_END,
            1.5,
            params=params,
            target_image=image,
            publish_delay_s=delay,
        )
        for delay in (0.0, 0.02)
    ]
    frames = PERCEPTION_DIAGNOSTICS_LABELS.index("frames")
    capture = 46 / 30.0  # the first capture after the flights' end at 1.5 s
    counts = []
    for t in (capture + 0.011, capture + 0.025):  # between the two publish times; after both
        for flight in flights:
            flight.simulator.AdvanceTo(t)
        counts.append([flight.output("diagnostics")[frames] for flight in flights])
    assert counts[0][1] == counts[0][0] - 1  # the background frame is not published yet
    assert counts[1][0] == counts[1][1] == counts[0][0]
    sync, background = flights
    assert background.output("map").version == sync.output("map").version
    for state in (CubeState.OBSTACLE, CubeState.TARGET, CubeState.IGNORED):
        np.testing.assert_array_equal(
            np.sort(background.output("map").centers(state), axis=0),
            np.sort(sync.output("map").centers(state), axis=0),
        )
    np.testing.assert_array_equal(
        background.output("target_estimate"), sync.output("target_estimate")
    )
    assert sync.output("target_estimate")[TARGET_ESTIMATE_LABELS.index("valid")] == 1.0
    timings = [
        PERCEPTION_DIAGNOSTICS_LABELS.index(k) for k in PERCEPTION_DIAGNOSTICS_LABELS if "ms_" in k
    ]
    same = np.setdiff1d(np.arange(len(PERCEPTION_DIAGNOSTICS_LABELS)), timings)
    np.testing.assert_array_equal(
        background.output("diagnostics")[same], sync.output("diagnostics")[same]
    )


def test_ports_and_bad_arguments():
    params = CameraParams()
    intrinsics = params.intrinsics()
    system = Perception(intrinsics=intrinsics, X_BC=RigidTransform(), rate_hz=params.rate_hz)
    assert system.get_name() == "perception"
    assert system.GetInputPort("vehicle_state").size() == 13
    assert system.GetOutputPort("target_estimate").size() == len(TARGET_ESTIMATE_LABELS)
    assert system.GetOutputPort("diagnostics").size() == len(PERCEPTION_DIAGNOSTICS_LABELS)
    context = system.CreateDefaultContext()
    assert system.GetOutputPort("map").Eval(context).counts()[CubeState.OBSTACLE] == 0
    # Before a capture, an update does nothing; a wrong-size image is rejected by name.
    system.GetInputPort("color_image").FixValue(context, ImageRgba8U(100, 100))
    system.GetInputPort("vehicle_state").FixValue(context, np.r_[1.0, np.zeros(12)])
    state = context.get_mutable_state()
    system.CalcForcedUnrestrictedUpdate(context, state)
    frames = PERCEPTION_DIAGNOSTICS_LABELS.index("frames")
    assert context.get_discrete_state(2).get_value()[frames] == 0.0  # no frame processed
    system.CalcForcedDiscreteVariableUpdate(context, context.get_mutable_discrete_state())
    assert context.get_discrete_state(0).get_value()[-1] == 1.0  # pose captured
    with pytest.raises(ValueError, match="color_image must be 752 x 480"):
        system.CalcForcedUnrestrictedUpdate(context, state)
    with pytest.raises(ValueError, match="processing_delay_s"):
        Perception(intrinsics=intrinsics, X_BC=RigidTransform(), processing_delay_s=0.05)
    for delay in (-0.01, 0.0325, float("nan")):  # the publish must come within the period
        with pytest.raises(ValueError, match="publish_delay_s must be in"):
            Perception(intrinsics=intrinsics, X_BC=RigidTransform(), publish_delay_s=delay)
    with pytest.raises(ValueError, match="X_BC"):
        Perception(intrinsics=intrinsics, X_BC=np.ones((4, 4)))
    with pytest.raises(ValueError, match="target_image"):
        Perception(intrinsics=intrinsics, X_BC=RigidTransform(), target_image=np.zeros((5, 5, 3)))
