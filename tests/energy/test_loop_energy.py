"""The energy report of real (short) runs of the full diagram: the unmodified loop passes every
block that is passive by design; a negative damper inserted in the coupling is flagged."""

import json

import numpy as np
import pytest

from hapticnav.cli import main
from hapticnav.config.scenario import load_scenario
from hapticnav.energy import run_energy_report
from hapticnav.energy.report import BLOCK_ORDER
from hapticnav.simulation.run import run

SHORT = ["duration_s=3.0", "viewer.record=false", "logging.plots=false"]
#: Blocks passive by construction (the master controller through its master-side tank).
PASSIVE_BY_DESIGN = list(BLOCK_ORDER)  # every block of the loop


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("energy_default")
    # The master-side tank forwards what it holds above 2 mJ (default 0.1 J, which the first
    # 3 s do not reach): packets flow through the delayed channel.
    tank = ["passivity.master_initial_energy_J=0.002", "passivity.master_send_threshold_J=0.002"]
    scenario = load_scenario(overrides=SHORT + ["channel.delay_s=0.1"] + tank)
    run(scenario, out_dir=out, progress=False)
    return out


def test_unmodified_loop_passes(default_run):
    code = main(["energy", str(default_run)])
    assert code == 0
    report = json.loads((default_run / "energy.json").read_text())
    blocks = report["blocks"]
    for name in PASSIVE_BY_DESIGN:
        assert blocks[name]["passivity"]["passive"], (name, blocks[name]["passivity"])
    # The vehicle's energy from Drake: hover at ~1 m after take-off, KE + PE gained equals the
    # rotors' work to within 1 % (the rest: the discrete plant's contact at lift-off).
    v = blocks["vehicle"]
    gained = v["stored_J"]["final"] - v["stored_J"]["initial"]
    assert gained > 1.0
    assert v["flows_J"]["rotors"] == pytest.approx(gained, rel=0.01)
    # Lossless point mass: the slave's ledger closes to 0.5 % of its throughput.
    s = blocks["virtual_slave"]
    assert s["balance_residual_J"] <= 5e-3 * s["passivity"]["scale_J"]
    # The tank's ledger: T(t) - T(0) = integral(D + R - I - S), to 1 % of the throughput.
    tank = blocks["passivity_supervisor"]
    assert tank["balance_residual_J"] <= 1e-2 * tank["passivity"]["scale_J"]
    # The channel under 0.1 s delay: sent = delivered + in transit + lost, exactly up to one
    # master step (the channel samples the master's counter once per tick).
    cb = report["channel_balance"]
    assert cb["delay_s"] == pytest.approx(0.1)
    assert cb["closure_error_J"] <= max(cb["largest_log_step_J"], 1e-12)
    assert cb["in_transit_J"] > 0.0
    for png in ("energy_tank.png", "energy_port_powers.png", "energy_flows.png"):
        assert (default_run / png).stat().st_size > 10_000
    assert "passive" in (default_run / "energy_summary.txt").read_text()


def test_negative_coupling_damper_is_flagged(tmp_path):
    """B_c = -10 N s/m (an active coupling; the scenario refuses it, so it is set after
    validation): the coupling's check fails; the supervised slave still passes (the tank pays
    the coupling's injection)."""
    scenario = load_scenario(overrides=SHORT)
    scenario.low_level_controller.coupling_damping_N_s_per_m = -10.0
    # The active coupling throws the virtual slave out of the room within a second, which the
    # divergence monitor rightly stops; this test is about the energy check, so it lets it run.
    scenario.health.enabled = False
    run(scenario, out_dir=tmp_path, progress=False)
    report = run_energy_report(tmp_path, plots=False, scenario=scenario)
    coupling = report["blocks"]["coupling"]["passivity"]
    assert not coupling["passive"]
    assert coupling["worst_margin_J"] < -3 * coupling["tolerance_J"]
    assert "coupling" in report["non_passive_blocks"]
    assert report["blocks"]["supervised_slave"]["passivity"]["passive"]
    logs = np.load(tmp_path / "logs.npz")
    assert logs["passivity_supervisor.tank_energy"].min() >= scenario.passivity.min_energy_J


def test_energy_command_rejects_a_folder_without_logs(tmp_path, capsys):
    assert main(["energy", str(tmp_path)]) == 2
    assert "RUN_DIR" in capsys.readouterr().err
