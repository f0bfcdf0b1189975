"""The master side is passive through its local controller (the master-side tank).

Sign convention (every port power is force . velocity, positive *into* the block named): the
haptic device's feedback port power ``P_fb = f_f . v_mid`` is positive when the master's
feedback pushes the handle along its motion, i.e. energy leaves the master controller and
enters the handle. A memoryless feedback law with no storage is passive only if
``integral(-P_fb) - E_sent >= 0`` at every time; the law ``f_f = k_f (v_v / alpha - p_m)``
alone violates it whenever ``P_fb > 0`` (it takes ``v_v`` from the slave, a signal, not
energy). The master-side tank stores what the handle gives the master (``-P_fb > 0``) and pays
what the master gives the handle (``P_fb > 0``): with ``T_m`` as the storage the energy balance
``T_m(t) - T_m(0) = integral(-P_fb) - E_sent`` closes, and ``T_m >= epsilon_m`` bounds what the
handle can ever receive.
"""

import json

import numpy as np
import pytest
from synthetic_logs import put, sample_times

from hapticnav.analysis.logs import LabelledLogs
from hapticnav.cli import main
from hapticnav.energy import LedgerParams, build_ledgers, check_passivity
from hapticnav.energy.powers import cumulative
from hapticnav.teleop.haptic import HapticDeviceModel, HapticDeviceParams
from hapticnav.teleop.master_tank import MasterTank
from hapticnav.teleop.tank import PassivityParams


def test_master_tank_is_the_exact_ledger_of_the_feedback_port():
    """A handle driven by a random hand and a random (often injecting) feedback for 2 s at
    2.5 kHz through the tank: T_m(n) - T_m(0) = -sum h P_fb - sent exactly (to rounding),
    T_m never below its floor, and the energy given to the handle never exceeds what the
    handle gave the master plus T_m(0) - epsilon_m."""
    device = HapticDeviceParams()
    params = PassivityParams(master_side=True)
    tank = MasterTank(params, device)
    model = HapticDeviceModel(device)
    rng = np.random.default_rng(3)
    p, v = np.zeros(3), np.zeros(3)
    p_out, v_out = np.zeros(3), np.zeros(3)
    T = tank.initial
    port_work = sent_total = given = taken = 0.0
    scaled = 0
    for _ in range(5000):
        f_h = rng.normal(size=3) * 2.0
        f_f = rng.normal(size=3) * 6.0 + 40.0 * v  # mostly along the motion: injecting
        s = tank.decide(T, 0.0, v, f_h, f_f, True)
        scaled += s < 1.0
        f = tank.displayed(f_f, True).copy()
        _, p_fb, _ = model.step(p, v, f_h, s * f, True, p_out, v_out)
        T, _, sent = tank.step(T, 0.0, tank.work(s, f, v, f_h))
        p, v = p_out.copy(), v_out.copy()
        w = model.h * p_fb  # energy out of the master into the handle over the step
        port_work += w
        given += max(w, 0.0)
        taken += max(-w, 0.0)
        sent_total += sent
        assert T >= params.master_min_energy_J - 1e-15
    assert scaled > 100  # the floor was reached and enforced
    assert T - tank.initial == pytest.approx(-port_work - sent_total, abs=1e-12)
    assert given <= taken + tank.initial - params.master_min_energy_J + 1e-12


def test_master_side_ledger_counts_the_tank_as_storage():
    """The tank pays 20 mW of feedback into a handle held at constant speed by the hand, which
    absorbs it (operator port -20 mW): device + master together hold 40 mJ less after 2 s,
    exactly what left through the operator's port, so the composite is lossless (margin 0),
    not an energy creator."""
    t = sample_times()
    logs = {}
    put(logs, "haptic_device.kinetic_energy", t, 0.01 + 0 * t)
    put(logs, "haptic_device.port_powers", t, np.column_stack([-0.02 + 0 * t, 0.02 + 0 * t]))
    put(logs, "haptic_device.dissipated_power", t, 0 * t)
    put(logs, "master_supervisor.tank_energy", t, 0.05 - 0.02 * t)
    put(logs, "master_supervisor.energy_packet", t, 0 * t)
    ledgers = build_ledgers(logs, LedgerParams())
    for name in ("master_controller", "master_side"):
        check = check_passivity(ledgers[name])
        assert check.passive, (name, check)
        assert abs(check.worst_margin_J) < 1e-12
    np.testing.assert_allclose(ledgers["master_side"].stored, 0.06 - 0.02 * t, atol=1e-15)


def test_default_loop_master_side_is_passive(release_run):
    """The release manoeuvre with the default supervisors: the feedback's positive work on the
    free handle is paid by the master-side tank, so every block passes, the master's included,
    and `hapticnav energy` exits 0."""
    scenario, out = release_run
    assert scenario.passivity.master_side
    assert main(["energy", str(out), "--no-plots"]) == 0
    blocks = json.loads((out / "energy.json").read_text())["blocks"]
    for name in ("master_controller", "master_side", "haptic_device", "supervised_slave"):
        assert blocks[name]["passivity"]["passive"], (name, blocks[name]["passivity"])
    # The feedback did give the handle energy after the release (the tank paid it) ...
    logs = LabelledLogs.of(np.load(out / "logs.npz"), out)
    t = logs.time("haptic_device.port_powers")
    p_fb = logs.columns("haptic_device.port_powers", "feedback")
    after = t >= 2.5
    assert cumulative(t[after], np.maximum(p_fb[after], 0.0))[-1] > 5e-3
    # ... and the master's ledger closes: T_m(t) - T_m(0) = integral(-P_fb) - sent, to the
    # trapezoid's error on the 100 Hz log (2 % of the energy through the port).
    mc = blocks["master_controller"]
    assert mc["balance_residual_J"] <= 0.02 * mc["passivity"]["scale_J"]
    T_m = np.ravel(logs["master_supervisor.tank_energy"])  # one column
    assert T_m.min() >= scenario.passivity.master_min_energy_J - 1e-12


def test_without_the_master_tank_the_check_sees_the_energy_created(release_run_slave_tank_only):
    """The same manoeuvre with the slave-side supervisor only: the master controller creates
    energy and the check says so, by the right amount: its margin is integral(-P_fb) minus
    the metered max(-P_fb, 0), i.e. minus the feedback's positive work on the handle."""
    scenario, out = release_run_slave_tank_only
    assert not scenario.passivity.master_side
    assert main(["energy", str(out), "--no-plots"]) == 3
    report = json.loads((out / "energy.json").read_text())
    assert "master_controller" in report["non_passive_blocks"]
    check = report["blocks"]["master_controller"]["passivity"]
    logs = LabelledLogs.of(np.load(out / "logs.npz"), out)
    t = logs.time("haptic_device.port_powers")
    p_fb = logs.columns("haptic_device.port_powers", "feedback")
    created = cumulative(t, np.maximum(p_fb, 0.0))[-1]
    assert check["worst_margin_J"] < -3 * check["tolerance_J"]
    assert check["final_margin_J"] == pytest.approx(-created, rel=0.2)
