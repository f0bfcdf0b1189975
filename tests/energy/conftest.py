"""Short real runs of the full diagram shared by the energy tests (oracle map, no camera)."""

import pytest

from hapticnav.config.scenario import load_scenario
from hapticnav.simulation.run import run

#: The hand pushes the handle 20 mm forward (v* = 0.25 m/s) from 0.5 s to 2.5 s, then lets go
#: with the feedback still displayed: the slave stops (clutch released, v* = 0) and the
#: feedback f_f = k_f (v_v / alpha - p_m) pushes the free handle back to the centre, doing
#: positive work on it (about k_f p_m^2 / 2 = 30 mJ) that the operator never put in.
RELEASE = [
    "duration_s=3.5",
    "map_source=ground_truth",
    "viewer.record=false",
    "logging.plots=false",
    "operator.default_haptic_on=true",
    "operator.segments=[{t_start_s: 0.5, t_end_s: 2.5, hand_on: true, haptic_on: true, "
    "p_des_start_m: [0.02, 0.0, 0.026], p_des_end_m: [0.02, 0.0, 0.026]}]",
]


@pytest.fixture(scope="session")
def release_run(tmp_path_factory):
    """The release manoeuvre with the default supervisors: ``(scenario, run folder)``."""
    scenario = load_scenario(overrides=RELEASE)
    out = tmp_path_factory.mktemp("release")
    run(scenario, out_dir=out, progress=False)
    return scenario, out


@pytest.fixture(scope="session")
def release_run_slave_tank_only(tmp_path_factory):
    """The same manoeuvre with the paper's slave-side supervisor only (no master-side tank)."""
    scenario = load_scenario(overrides=RELEASE + ["passivity.master_side=false"])
    out = tmp_path_factory.mktemp("release_slave_only")
    run(scenario, out_dir=out, progress=False)
    return scenario, out
