"""The low-level controller on the MultibodyPlant vehicle: hover, step response, loop tracking."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.analysis.logs import columns
from hapticnav.common.labels import STATE_LABELS, XYZ
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.control.flight import (
    GRAVITY_M_PER_S2,
    GROUND_MARGIN_M,
    ground_idle,
    on_the_ground,
)
from hapticnav.simulation.run import run
from hapticnav.systems.low_level import LowLevelController
from hapticnav.systems.quadrotor import AddQuadrotorPlant


def _closed_loop(scenario, x_desired):
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    ctrl = builder.AddSystem(
        LowLevelController(params=scenario.low_level_controller, vehicle=quad.vehicle)
    )
    builder.Connect(
        quad.plant.get_state_output_port(quad.model_instance), ctrl.GetInputPort("vehicle_state")
    )
    builder.Connect(ctrl.GetOutputPort("rotor_thrusts"), quad.rotor_saturation.get_input_port())
    src = builder.AddSystem(ConstantVectorSource(np.asarray(x_desired, dtype=float)))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(src.get_output_port(), ctrl.GetInputPort("x_desired"))
    builder.Connect(zero.get_output_port(), ctrl.GetInputPort("v_desired"))
    state_log = LogVectorOutput(
        quad.plant.get_state_output_port(quad.model_instance), builder, publish_period=0.01
    )
    thrust_log = LogVectorOutput(ctrl.GetOutputPort("rotor_thrusts"), builder, 0.01)
    diagram = builder.Build()
    return diagram, quad, state_log, thrust_log


def test_hover_each_rotor_carries_a_quarter_of_the_weight(make_scenario):
    scenario = make_scenario("vehicle.initial_position_m=[-2.0, 0.0, 1.0]")
    p0 = scenario.vehicle.initial_position_m
    diagram, quad, state_log, thrust_log = _closed_loop(scenario, p0)
    sim = Simulator(diagram)
    sim.AdvanceTo(3.0)
    ctx = sim.get_context()
    thrusts = thrust_log.FindLog(ctx).data()[:, -1]
    expected = quad.vehicle.mass_kg * GRAVITY_M_PER_S2 / 4.0
    np.testing.assert_allclose(thrusts, expected, rtol=0.01)
    state = state_log.FindLog(ctx).data()[:, -1]
    np.testing.assert_allclose(columns(state, STATE_LABELS, *XYZ), p0, atol=1e-3)


def test_on_the_floor_the_rotors_idle_and_the_vehicle_takes_off_when_the_reference_leaves_it(
    make_scenario,
):
    scenario = make_scenario()  # the default start: standing on the floor
    p0 = np.array(scenario.vehicle.initial_position_m)
    diagram, quad, state_log, thrust_log = _closed_loop(scenario, p0)
    assert quad.vehicle.rest_height_m == pytest.approx(0.1)  # the collision box's half height
    sim = Simulator(diagram)
    sim.AdvanceTo(2.0)
    ctx = sim.get_context()
    hover = quad.vehicle.mass_kg * GRAVITY_M_PER_S2 / 4.0
    fraction = scenario.low_level_controller.ground_idle_thrust_fraction
    thrusts = thrust_log.FindLog(ctx).data()[:, 1:]
    np.testing.assert_allclose(thrusts, fraction * hover, rtol=1e-12)  # alike: no moments
    xyz = columns(state_log.FindLog(ctx).data().T, STATE_LABELS, *XYZ)
    # The floor carries the rest of the weight: the vehicle settles into the contact's
    # compliance (a tenth of the weight) and does not move sideways.
    assert np.all(np.abs(xyz[:, :2] - p0[:2]) < 1e-5)
    assert np.all((xyz[:, 2] <= p0[2] + 1e-6) & (xyz[:, 2] > p0[2] - 2e-3))
    # A reference above the floor: the PD loop flies it.
    diagram, _, state_log, thrust_log = _closed_loop(scenario, p0 + [0.0, 0.0, 0.5])
    sim = Simulator(diagram)
    sim.AdvanceTo(3.0)
    ctx = sim.get_context()
    assert thrust_log.FindLog(ctx).data()[:, 1].mean() > hover  # climbing
    z = columns(state_log.FindLog(ctx).data()[:, -1], STATE_LABELS, "z")
    assert z == pytest.approx(p0[2] + 0.5, abs=0.02)


def test_the_ground_idle_rule_and_thrusts():
    top = 0.1 + GROUND_MARGIN_M
    assert on_the_ground(0.1, 0.1, 0.1) and on_the_ground(-1.0, top, 0.1)
    assert not on_the_ground(top + 1e-6, 0.1, 0.1)  # the reference left the floor
    assert not on_the_ground(0.1, top + 1e-6, 0.1)  # the estimate says it is up
    assert not on_the_ground(float("nan"), 0.1, 0.1)  # a NaN reference is no ground
    np.testing.assert_allclose(ground_idle([1.0, 1.0, 1.0, 1.0], 0.9), 0.9)


def test_one_metre_step_settles_with_bounded_overshoot(make_scenario):
    """Documented: |error| < 2 cm within 3.0 s of a 1 m step in x, overshoot < 10 %."""
    scenario = make_scenario("vehicle.initial_position_m=[-3.0, 0.0, 1.0]")
    target = np.array([-2.0, 0.0, 1.0])
    diagram, _, state_log, _ = _closed_loop(scenario, target)
    sim = Simulator(diagram)
    sim.AdvanceTo(6.0)
    log = state_log.FindLog(sim.get_context())
    t, x = log.sample_times(), log.data().T
    p = columns(x, STATE_LABELS, *XYZ)
    err = np.linalg.norm(p - target, axis=1)
    settled = t[np.flatnonzero(err >= 0.02)[-1] + 1]
    assert settled < 3.0, f"settling time {settled:.2f} s"
    overshoot = p[:, 0].max() - target[0]
    assert overshoot < 0.10, f"overshoot {overshoot:.3f} m"
    # Altitude barely moves during a horizontal step.
    assert np.abs(p[:, 2] - 1.0).max() < 0.05


@pytest.mark.slow
def test_scripted_loop_tracking(make_scenario, tmp_path):
    """Documented: the scripted loop at 0.5 m/s is tracked with an RMS error < 5 cm."""
    scenario = make_scenario("reference_source=scripted", "duration_s=57", "logging.plots=false")
    result = run(scenario, out_dir=tmp_path, progress=False)
    m = result.metrics
    assert m["status"] == "completed"
    assert m["tracking_rms_m"] < 0.05, m
    assert m["tracking_max_m"] < 0.15, m
    assert m["collisions"] == 0
    assert m["min_clearance_m"] > 0.3
    p = result.columns(TRUTH_LOG, *XYZ)
    # It took off, flew the loop (x spanned most of the ellipse) and landed near its start.
    assert p[:, 2].max() > 0.95
    assert np.ptp(p[:, 0]) > 5.0
    np.testing.assert_allclose(p[-1], scenario.vehicle.initial_position_m, atol=0.05)


def test_thrust_clip_on_floats_is_numpys_to_the_bit():
    """The controller's clip of the rotor thrusts on floats gives ``np.clip``'s numbers,
    including a NaN, ``-0.0`` and values on and beyond both bounds."""
    from hapticnav.control.flight import _clip

    rng = np.random.default_rng(3)
    high = 4.5
    values = np.r_[rng.normal(0.0, 6.0, 4000), -0.0, 0.0, np.nan, np.inf, -np.inf, high, -1e-300]
    ours = np.array(_clip(values.tolist(), high))
    assert np.array_equal(ours.view(np.int64), np.clip(values, 0.0, high).view(np.int64))
    assert np.all((ours[~np.isnan(ours)] >= 0.0) & (ours[~np.isnan(ours)] <= high))


class _TiltedEstimate(LeafSystem):
    """The plant's state with its attitude tilted by ``tilt_rad`` about W's y axis: an
    estimate whose tilt is wrong, as a visual odometry's can be by a few tenths of a degree."""

    def __init__(self, tilt_rad: float):
        super().__init__()
        self._q = RotationMatrix.MakeYRotation(tilt_rad)
        self._in = self.DeclareVectorInputPort("state", 13)
        self.DeclareVectorOutputPort("estimate", 13, self._calc)

    def _calc(self, context, output):
        x = np.array(self._in.Eval(context))
        R = self._q @ RotationMatrix(Quaternion(x[:4] / np.linalg.norm(x[:4])))
        x[:4] = R.ToQuaternion().wxyz()
        output.SetFromVector(x)


def _hover_on_a_tilted_estimate(scenario, tilt_rad, duration_s):
    builder = DiagramBuilder()
    quad = AddQuadrotorPlant(builder, scenario)
    ctrl = builder.AddSystem(
        LowLevelController(params=scenario.low_level_controller, vehicle=quad.vehicle)
    )
    tilted = builder.AddSystem(_TiltedEstimate(tilt_rad))
    builder.Connect(quad.plant.get_state_output_port(quad.model_instance), tilted.get_input_port())
    builder.Connect(tilted.get_output_port(), ctrl.GetInputPort("vehicle_state"))
    builder.Connect(ctrl.GetOutputPort("rotor_thrusts"), quad.rotor_saturation.get_input_port())
    p0 = np.asarray(scenario.vehicle.initial_position_m, dtype=float)
    src = builder.AddSystem(ConstantVectorSource(p0))
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    builder.Connect(src.get_output_port(), ctrl.GetInputPort("x_desired"))
    builder.Connect(zero.get_output_port(), ctrl.GetInputPort("v_desired"))
    state_log = LogVectorOutput(
        quad.plant.get_state_output_port(quad.model_instance), builder, publish_period=0.01
    )
    coupling_log = LogVectorOutput(ctrl.GetOutputPort("F_c"), builder, publish_period=0.01)
    sim = Simulator(builder.Build())
    sim.AdvanceTo(duration_s)
    ctx = sim.get_context()
    p = columns(state_log.FindLog(ctx).data()[:, -1], STATE_LABELS, *XYZ)
    return p - p0, coupling_log.FindLog(ctx).data()[:, -1]


@pytest.mark.parametrize("integral", [True, False])
def test_a_tilt_error_of_the_estimate_leaves_no_steady_error_or_coupling_pull(
    make_scenario, integral
):
    """A 0.5 deg tilt error of the estimate misdirects the thrust by g sin(0.5 deg) = 8.6 cm/s^2
    sideways. The PD loop holds the vehicle off its reference by that over k_p (1.4 cm) and the
    coupling pulls the virtual slave by K_c times it; the integral learns the force, and both
    go to zero (the vehicle hovers where it was asked to)."""
    tilt = np.radians(0.5)
    overrides = ["vehicle.initial_position_m=[-2.0, 0.0, 1.0]"]
    if not integral:
        overrides.append("low_level_controller.position_integral_time_s=.inf")
    scenario = make_scenario(*overrides)
    llc = scenario.low_level_controller
    offset, F_c = _hover_on_a_tilted_estimate(scenario, tilt, 8.0)
    # The tilt about +y leans the thrust towards +x: the PD loop's steady error in x.
    steady = GRAVITY_M_PER_S2 * np.sin(tilt) / llc.position_natural_frequency_rad_per_s**2
    assert steady == pytest.approx(0.0137, abs=5e-4)
    if integral:
        assert np.abs(offset).max() < 0.05 * steady
        assert np.abs(F_c).max() < 0.05 * llc.coupling_stiffness_N_per_m * steady
    else:
        assert abs(offset[0]) == pytest.approx(steady, rel=0.1)
        assert abs(F_c[0]) == pytest.approx(llc.coupling_stiffness_N_per_m * steady, rel=0.1)


def test_the_integral_holds_outside_its_band_and_is_clamped():
    from hapticnav.control.flight import PositionIntegral

    dt = 0.002
    integral = PositionIntegral(
        position_wn=2.5, integral_time_s=2.0, band=0.1, max_accel=1.0, dt=dt
    )
    assert integral.active
    a = integral.step((0.0, 0.0, 0.0), (0.05, 0.5, -0.05), (0.0, 0.0, 0.0))
    # Within the band: k_p / T_i * e * dt; beyond it (y: a 0.5 m transient) it holds.
    np.testing.assert_allclose(a, (6.25 / 2.0 * 0.05 * dt, 0.0, -6.25 / 2.0 * 0.05 * dt))
    a = (0.999, 0.0, -0.999)
    for _ in range(1000):
        a = integral.step(a, (0.05, 0.0, -0.05), (0.0, 0.0, 0.0))
    assert a == (1.0, 0.0, -1.0)
    none = PositionIntegral(
        position_wn=2.5, integral_time_s=float("inf"), band=0.1, max_accel=1.0, dt=dt
    )
    assert not none.active
