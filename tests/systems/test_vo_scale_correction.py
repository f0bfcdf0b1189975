"""The ``visual_odometry`` block's scale correction: wired to the ``odometry``'s scale (a held
value, so the diagram has no algebraic loop), and a scale read on that port rescales the VO's
map about its gauge, in a ramp, and is counted in the diagnostics."""

import math

import numpy as np
import pytest

from hapticnav.common.run_schema import VO_DIAGNOSTICS_LABELS
from hapticnav.config.resources import SCENARIOS_DIR
from hapticnav.config.scenario import load_scenario
from hapticnav.diagram.builder import build_diagram
from hapticnav.odometry.params import VisualOdometryParams
from hapticnav.odometry.vo import _Kf
from hapticnav.perception.camera_model import CameraIntrinsics, look_at
from hapticnav.systems.visual_odometry import VisualOdometry


def _small(overrides=()):
    return load_scenario(
        SCENARIOS_DIR / "vision_only.yaml",
        overrides=["camera.width_px=64", "camera.height_px=48", "viewer.record=false", *overrides],
    )


def test_the_vo_reads_the_odometrys_scale_and_the_diagram_has_no_loop():
    built = build_diagram(_small())
    diagram = built.diagram
    vo = diagram.GetSubsystemByName("visual_odometry")
    odometry = diagram.GetSubsystemByName("odometry")
    source = diagram.connection_map()[(vo, vo.GetInputPort("scale_drift").get_index())]
    assert source == (odometry, odometry.GetOutputPort("scale_drift").get_index())
    # The odometry's scale is computed from its discrete state alone (no direct feedthrough
    # from the poses it reads), so the context evaluates without an algebraic loop.
    port = odometry.GetOutputPort("scale_drift")
    assert not odometry.HasDirectFeedthrough(
        odometry.GetInputPort("pose_measurement").get_index(), port.get_index()
    )
    context = diagram.CreateDefaultContext()
    assert list(port.Eval(odometry.GetMyContextFromRoot(context))) == [-1.0, 0.0]


def _tracking_vo_system(params):
    intrinsics = CameraIntrinsics.from_fov(64, 48)
    system = VisualOdometry(
        intrinsics=intrinsics, X_BC=np.eye(4), params=params, rate_hz=30.0, scale_window_s=4.0
    )
    context = system.CreateDefaultContext()
    holder = context.get_abstract_state(0).get_value()
    holder.vo = system._new_holder().vo
    holder.corrector = system._new_corrector()
    vo = holder.vo
    rng = np.random.default_rng(0)
    vo.points = rng.uniform([2, -1, 0], [4, 1, 2], (40, 3))
    p0 = np.array([0.0, 0.0, 0.4])
    vo.keyframes = [
        _Kf(0.0, None, look_at(p0 + d, p0 + d + [1, 0, 0]), fixed=k < 2)
        for k, d in enumerate(([0, 0, 0], [0, 0, 0.25], [0.3, 0.4, 0.3]))
    ]
    vo.state = "tracking"
    vo.n_initialisations = 1
    holder.n_initialisations = 1
    return system, context, holder, p0


def test_a_scale_on_the_port_rescales_the_map_about_its_gauge_in_a_ramp():
    params = VisualOdometryParams()
    system, context, holder, p0 = _tracking_vo_system(params)
    system.GetInputPort("scale_drift").FixValue(context, [0.9, 0.1])
    vo = holder.vo
    before = np.linalg.norm(vo.points - p0, axis=1)
    ramp = round(params.scale_correction_ramp_s * 30.0)
    for k in range(ramp + 30):  # the confirmation (0.5 s), the ramp, then the wait
        system._correct_scale(context, holder, 1.0 + k / 30.0)
    expected = 0.9 ** (-params.scale_correction_gain)
    assert holder.corrector.n_corrections == 1  # then the hold-off (a window)
    assert holder.corrector.accumulated == pytest.approx(expected)
    assert np.allclose(np.linalg.norm(vo.points - p0, axis=1), before * expected)
    assert np.allclose(vo.keyframes[0].X_WC[:3, 3], p0)  # the gauge stays
    labels = VO_DIAGNOSTICS_LABELS
    assert "scale_corrections" in labels and "scale_correction" in labels


@pytest.mark.parametrize("late_shift_m", [0.0, 0.05])
def test_long_after_the_initialisation_the_pose_moves_by_the_late_bound(late_shift_m):
    """A scale error read long after the initialisation is mostly the map's recent drift: the
    pose moves by at most scale_correction_late_max_shift_m (0: it stays, the distances from
    it scale)."""
    params = VisualOdometryParams(scale_correction_late_max_shift_m=late_shift_m)
    system, context, holder, p0 = _tracking_vo_system(params)
    system.GetInputPort("scale_drift").FixValue(context, [0.9, 0.1])
    vo = holder.vo
    camera = p0 + np.array([3.0, 1.0, 0.5])
    vo.prev_X_WC = look_at(camera, camera + [1, 0, 0])
    t0 = params.scale_correction_gauge_s + 1.0  # the initialisation was seen at 0 s
    before = np.linalg.norm(vo.points - camera, axis=1)
    for k in range(80):
        system._correct_scale(context, holder, t0 + k / 30.0)
    expected = 0.9 ** (-params.scale_correction_gain)
    assert holder.corrector.accumulated == pytest.approx(expected)
    moved = np.linalg.norm(vo.prev_X_WC[:3, 3] - camera)
    assert moved == pytest.approx(late_shift_m, abs=1e-9)
    if late_shift_m == 0.0:
        assert np.allclose(np.linalg.norm(vo.points - camera, axis=1), before * expected)


@pytest.mark.parametrize("off", ["switched off", "unconnected", "undefined"])
def test_no_correction_when_switched_off_unconnected_or_undefined(off):
    params = VisualOdometryParams(scale_correction=off != "switched off")
    system, context, holder, p0 = _tracking_vo_system(params)
    if off == "undefined":
        system.GetInputPort("scale_drift").FixValue(context, [-1.0, 0.01])
    elif off == "switched off":
        system.GetInputPort("scale_drift").FixValue(context, [0.9, 0.1])
        assert system._new_corrector() is None
        return
    points = holder.vo.points.copy()
    for k in range(40):
        system._correct_scale(context, holder, 1.0 + k / 30.0)
    assert holder.corrector.n_corrections == 0
    assert np.array_equal(holder.vo.points, points)
    assert math.isclose(holder.corrector.accumulated, 1.0)


def test_a_persistent_error_late_in_the_map_is_corrected_about_its_gauge():
    """Readings of 0.965 late in the map: below the late threshold (8 %), so only the
    persistent rule corrects them, once they span a window (4 s at 30 Hz), and about the
    gauge (within scale_correction_max_shift_m of the pose): the map's error since its start
    goes with it. Without the rule (.inf, the default) nothing is corrected."""
    for threshold in (0.03, math.inf):
        params = VisualOdometryParams(scale_correction_persistent_threshold=threshold)
        system, context, holder, p0 = _tracking_vo_system(params)
        system.GetInputPort("scale_drift").FixValue(context, [0.965, 0.05])
        vo = holder.vo
        camera = p0 + np.array([1.0, 0.5, 0.3])  # 1.2 m from the gauge: a 2 cm move
        vo.prev_X_WC = look_at(camera, camera + [1, 0, 0])
        before = np.linalg.norm(vo.points - p0, axis=1)
        t0 = params.scale_correction_gauge_s + 1.0
        for k in range(200):
            system._correct_scale(context, holder, t0 + k / 30.0)
        if math.isinf(threshold):
            assert holder.corrector.n_corrections == 0
            continue
        (correction,) = holder.corrector.corrections
        assert correction.rule == "persistent"
        assert correction.time_s == pytest.approx(t0 + 119 / 30.0)
        expected = 0.965 ** (-params.scale_correction_gain)
        assert holder.corrector.accumulated == pytest.approx(expected)
        assert np.allclose(np.linalg.norm(vo.points - p0, axis=1), before * expected)
        assert np.allclose(vo.keyframes[0].X_WC[:3, 3], p0)  # about the gauge


def _fly_takeoff(system, context, holder, p0, scale, lose_at_s=None):
    """Frames at 30 Hz: static at the gauge until 0.5 s, then a climb of 1 m over 3 s that
    the VO poses with its map ``scale`` times the truth about the gauge; the IMU's integral
    is the truth's (bias 0). Each frame runs the take-off fit, then the scale correction."""
    from hapticnav.odometry.vo import VoFrameResult

    for k in range(int(7.0 * 30)):
        t = k / 30.0
        u = min(max((t - 0.5) / 3.0, 0.0), 1.0)
        z = 10 * u**3 - 15 * u**4 + 6 * u**5
        vz = (30 * u**2 - 60 * u**3 + 30 * u**4) / 3.0 if 0 < u < 1 else 0.0
        if lose_at_s is not None and t >= lose_at_s:
            holder.vo.n_lost = 1
        capture = np.zeros(22)
        capture[0], capture[11], capture[21] = t, vz, 1.0
        imu = np.r_[0.0, 0.0, vz, 0.0, 0.0, z, 0.0, 0.0, 0.0]
        X = holder.vo.keyframes[0].X_WC.copy()
        if t < 0.5:
            result = VoFrameResult(t, "static", X_WC=X, static=True)
        else:
            X[2, 3] = p0[2] + scale * z
            result = VoFrameResult(t, "tracking", X_WC=X)
        if holder.takeoff is not None:  # as _process calls it
            system._fit_takeoff(holder, capture, np.eye(3), imu, result)
        holder.vo.prev_X_WC = X
        system._correct_scale(context, holder, t)


@pytest.mark.parametrize("lost", [False, True])
def test_the_takeoffs_scale_rescales_the_first_map_once_about_its_gauge(lost):
    """A map 4 % short over its take-off: the fit (from the last static frame, for
    takeoff_scale_s) measures it and the map is rescaled by its inverse in full about the
    gauge, rule "takeoff"; a loss before the fit's end abandons it."""
    params = VisualOdometryParams()
    system, context, holder, p0 = _tracking_vo_system(params)
    system.GetInputPort("scale_drift").FixValue(context, [-1.0, 0.0])
    holder.takeoff = system._new_holder().takeoff
    vo = holder.vo
    vo.keyframes[0].X_WC = look_at(p0, p0 + [1, 0, 0])
    before = np.linalg.norm(vo.points - p0, axis=1)
    _fly_takeoff(system, context, holder, p0, 0.96, lose_at_s=3.0 if lost else None)
    corrector = holder.corrector
    if lost:
        assert holder.takeoff is None and corrector.n_corrections == 0
        assert np.allclose(np.linalg.norm(vo.points - p0, axis=1), before)
        assert math.isnan(holder.takeoff_reading)  # no fit was made
        return
    assert holder.takeoff_reading == pytest.approx(0.96, rel=1e-3)  # the diagnostics' reading
    (correction,) = corrector.corrections
    assert correction.rule == "takeoff"
    assert correction.scale == pytest.approx(0.96, rel=1e-3)
    assert corrector.accumulated == pytest.approx(1 / 0.96, rel=1e-3)
    assert np.allclose(np.linalg.norm(vo.points - p0, axis=1), before / 0.96, rtol=1e-3)
    assert np.allclose(vo.keyframes[0].X_WC[:3, 3], p0)  # the gauge stays
    # About the gauge, not the camera 1 m above it: the pose moves with the map (4 cm), and
    # the error the map's scale left since the start goes with it.
    assert np.allclose(holder.about_W, p0)


@pytest.mark.parametrize("scale", [-0.5, 0.0, 0.7, 1.3])
def test_a_takeoff_fit_beyond_any_takeoffs_error_is_not_applied(scale):
    """A fit of 0.7 or 1.3 (beyond 20 %) or not positive is not the map's scale: dropped, the
    map left as it is (the scale-drift monitor names such errors)."""
    system, context, holder, p0 = _tracking_vo_system(VisualOdometryParams())
    system.GetInputPort("scale_drift").FixValue(context, [-1.0, 0.0])
    holder.takeoff_scale = scale
    points = holder.vo.points.copy()
    for k in range(40):
        system._correct_scale(context, holder, 1.0 + k / 30.0)
    assert holder.corrector.n_corrections == 0 and math.isnan(holder.takeoff_scale)
    assert np.array_equal(holder.vo.points, points)
