"""Energy ledgers of hand-built runs against closed-form energies; the passivity check."""

import numpy as np
import pytest
from synthetic_logs import put, sample_times

from hapticnav.analysis.logs import column_index
from hapticnav.diagram.signals import STATE_LABELS, VELOCITY, XYZ
from hapticnav.energy import LedgerParams, build_ledgers, channel_balance, check_passivity
from hapticnav.energy.powers import coupling_powers, cumulative, rotor_power


def test_constant_force_on_known_mass_matches_closed_form():
    """F = 2 N on the virtual slave's coupling port, m = 0.75 kg, from rest, no damper:
    KE(t) = F^2 t^2 / (2 m) and the port's work is the same (trapezoid exact: P is linear)."""
    m, F = 0.75, 2.0
    t = sample_times()
    v = F * t / m
    logs = {}
    put(logs, "virtual_slave.kinetic_energy", t, 0.5 * m * v**2)
    put(logs, "virtual_slave.port_powers", t, np.column_stack([0 * t, F * v, 0 * t]))
    ledgers = build_ledgers(logs, LedgerParams())
    slave = ledgers["virtual_slave"]
    closed = F**2 * t**2 / (2 * m)
    np.testing.assert_allclose(slave.stored, closed, rtol=0, atol=1e-12)
    np.testing.assert_allclose(slave.flows["coupling"], closed, rtol=0, atol=1e-12)
    check = check_passivity(slave)
    assert check.passive
    assert abs(check.worst_margin_J) < 1e-12  # lossless: the margin is zero
    assert check.scale_J == pytest.approx(2 * closed[-1], rel=1e-12)


def test_vehicle_climb_with_constant_thrust():
    """Four rotors of thrust T lift a known mass straight up from rest: the rotors' work
    4 T z(t) equals KE + PE gained, and the ledger's losses are zero."""
    m, g, T = 0.75, 9.81, 2.5
    a = 4 * T / m - g
    t = sample_times(1.0)
    z, vz = 0.5 * a * t**2, a * t
    state = np.zeros((len(t), len(STATE_LABELS)))
    state[:, column_index(STATE_LABELS, "qw")] = 1.0
    state[:, column_index(STATE_LABELS, "z")] = z
    state[:, column_index(STATE_LABELS, "vz")] = vz
    logs = {}
    put(logs, "plant.vehicle_state", t, state)
    put(logs, "low_level_controller.rotor_thrusts", t, np.full((len(t), 4), T))
    rotors = np.array([[0.2, 0, 0], [0, 0.2, 0], [-0.2, 0, 0], [0, -0.2, 0]])
    params = LedgerParams(rotor_positions_B=rotors, moment_ratios_m=np.array([1, -1, 1, -1.0]))
    ke, pe = 0.5 * m * vz**2, m * g * z
    ledgers = build_ledgers(logs, params, vehicle_energy=(ke, pe))
    vehicle = ledgers["vehicle"]
    np.testing.assert_allclose(vehicle.flows["rotors"][-1], 4 * T * z[-1], rtol=1e-3)
    assert np.max(np.abs(vehicle.flows["losses"])) < 1e-3 * (ke[-1] + pe[-1])
    assert check_passivity(vehicle).passive


def test_rotor_power_of_a_spinning_hovering_vehicle():
    """Hovering in place while yawing at w: only the drag moments do work, sum c_i T_i w."""
    T = np.array([[1.0, 2.0, 3.0, 4.0]])
    state = np.zeros((1, len(STATE_LABELS)))
    state[0, column_index(STATE_LABELS, "qw")] = 1.0
    state[0, column_index(STATE_LABELS, "wz")] = 0.5
    r = np.array([[0.2, 0, 0], [0, 0.2, 0], [-0.2, 0, 0], [0, -0.2, 0]])
    c = np.array([0.016, -0.016, 0.016, -0.016])
    assert rotor_power(state, T, r, c)[0] == pytest.approx(0.5 * (c * T[0]).sum(), abs=1e-15)


def _coupling_logs(B_c, K_c=5.0, duration=4.0):
    """The vehicle oscillates about a virtual slave held at rest; F_c from the coupling law."""
    t = sample_times(duration)
    w, A = 3.0, 0.2
    x_r = np.column_stack([A * np.sin(w * t), 0 * t, 0 * t])
    v_r = np.column_stack([A * w * np.cos(w * t), 0 * t, 0 * t])
    state = np.zeros((len(t), len(STATE_LABELS)))
    state[:, column_index(STATE_LABELS, "qw")] = 1.0
    state[:, column_index(STATE_LABELS, *XYZ)] = x_r
    state[:, column_index(STATE_LABELS, *VELOCITY)] = v_r
    zeros = np.zeros((len(t), 3))
    logs = {}
    put(logs, "plant.vehicle_state", t, state)
    put(logs, "virtual_slave.x_v", t, zeros)
    put(logs, "virtual_slave.v_v", t, zeros)
    put(logs, "low_level_controller.F_c", t, K_c * x_r + B_c * v_r)
    params = LedgerParams(coupling_stiffness_N_per_m=K_c, coupling_damping_N_s_per_m=B_c)
    return logs, params, t


def test_coupling_damper_dissipates_closed_form():
    logs, params, t = _coupling_logs(B_c=2.0)
    coupling = build_ledgers(logs, params)["coupling"]
    check = check_passivity(coupling)
    assert check.passive
    # Dissipated = integral of B_c |v_r|^2 = B_c A^2 w^2 (t/2 + sin(2 w t)/(4 w)).
    A, w, T = 0.2, 3.0, t[-1]
    closed = 2.0 * A**2 * w**2 * (T / 2 + np.sin(2 * w * T) / (4 * w))
    assert check.final_margin_J == pytest.approx(closed, rel=2e-3)


def test_negative_damper_in_the_coupling_is_flagged():
    """A negative damper (B_c = -2 N s/m) is an active element: the check must fail, by about
    the energy it creates, far beyond the tolerance."""
    logs, params, t = _coupling_logs(B_c=-2.0)
    check = check_passivity(build_ledgers(logs, params)["coupling"])
    assert not check.passive
    A, w, T = 0.2, 3.0, t[-1]
    created = 2.0 * A**2 * w**2 * (T / 2 + np.sin(2 * w * T) / (4 * w))
    assert check.worst_margin_J == pytest.approx(-created, rel=2e-3)
    assert check.worst_margin_J < -10 * check.tolerance_J


def test_small_active_element_is_flagged_relative_to_the_energies_involved():
    """A weakly negative damper (B_c = -0.05 N s/m: each cycle it creates ~5 % of the energy the
    spring exchanges) is caught once its created energy exceeds 2 % of the energies involved;
    ten times weaker, it is within the tolerance (the check's resolution, documented)."""
    logs, params, _ = _coupling_logs(B_c=-0.05, K_c=5.0, duration=20.0)
    check = check_passivity(build_ledgers(logs, params)["coupling"])
    assert not check.passive
    assert -check.worst_margin_J / check.scale_J > 0.02
    logs, params, _ = _coupling_logs(B_c=-0.005, K_c=5.0, duration=20.0)
    assert check_passivity(build_ledgers(logs, params)["coupling"]).passive


def test_supervised_slave_flags_energy_beyond_received_plus_budget():
    """The supervised slave may give out at most the channel's energy plus T(0) - epsilon."""
    t = sample_times(2.0)
    ke = np.zeros(len(t))
    # The slave pushes the vehicle with a constant 1 W through the coupling (energy out).
    logs = {}
    put(logs, "virtual_slave.kinetic_energy", t, ke)
    put(logs, "virtual_slave.port_powers", t, np.column_stack([0 * t, -1.0 + 0 * t, 0 * t]))
    put(logs, "passivity_supervisor.tank_energy", t, 1.0 - t)
    put(logs, "passivity_supervisor.dissipated_power", t, 0 * t)
    put(logs, "channel.energy_packet_out", t, 0.25 * t)  # 0.5 J delivered over 2 s
    params = LedgerParams(tank_initial_J=1.0, tank_floor_J=0.01)
    check = check_passivity(build_ledgers(logs, params)["supervised_slave"])
    # Given out 2 J > 0.5 J received + 0.99 J budget: fails by 0.51 J at the end.
    assert not check.passive
    assert check.worst_margin_J == pytest.approx(0.5 + 0.99 - 2.0, abs=1e-9)
    assert check.worst_time_s == pytest.approx(2.0)


def test_channel_balance_under_delay():
    """Packets sent at 1 kHz arrive k ticks later: delivered(t) = sent(t - d)."""
    t = sample_times(3.0)
    d = 0.5
    sent = 0.1 * t**2
    delivered = np.where(t >= d, 0.1 * (t - d) ** 2, 0.0)
    logs = {}
    put(logs, "master_controller.energy_packet", t, sent)
    put(logs, "channel.energy_packet_out", t, delivered)
    put(logs, "channel.energy_in_transit", t, sent - delivered)
    put(logs, "channel.energy_lost", t, 0 * t)
    params = LedgerParams(channel_delay_s=d)
    cb = channel_balance(logs, params)
    assert cb["closure_error_J"] < 1e-12
    assert cb["delay_error_J"] < 1e-12
    assert cb["in_transit_J"] == pytest.approx(0.1 * (9 - 6.25))
    ch = check_passivity(build_ledgers(logs, params)["channel"])
    assert ch.passive and abs(ch.worst_margin_J) < 1e-12
    # A channel that delivers more than was sent (energy created in transit) fails.
    logs["channel.energy_packet_out"] = (delivered * 1.01)[:, None]
    assert not check_passivity(build_ledgers(logs, params)["channel"]).passive


def test_helpers():
    t = np.array([0.0, 1.0, 3.0])
    np.testing.assert_allclose(cumulative(t, np.array([0.0, 2.0, 2.0])), [0.0, 1.0, 5.0])
    F = np.array([[1.0, 0, 0]])
    p_s, p_v, stored, diss = coupling_powers(F, [[0.1, 0, 0]], [[2.0, 0, 0]], [[0, 0, 0]],
                                             [[1.0, 0, 0]], 4.0, 3.0)  # fmt: skip
    assert (p_s[0], p_v[0]) == (-1.0, 2.0)
    assert stored[0] == pytest.approx(0.02) and diss[0] == pytest.approx(3.0)
