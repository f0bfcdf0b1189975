"""The low-level controller on the MultibodyPlant vehicle: hover, step response, loop tracking."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from hapticnav.analysis.logs import columns
from hapticnav.common.labels import STATE_LABELS, XYZ
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.control.flight import GRAVITY_M_PER_S2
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
