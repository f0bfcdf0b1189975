"""Sweep grid expansion, failed-run handling, resumption, and a real two-point sweep on a
Dask LocalCluster (the example script)."""

import csv
import json
import runpy
from pathlib import Path

import pytest

from hapticnav.common.errors import ConfigError
from hapticnav.simulation.sweep import (
    SweepSpec,
    expand_grid,
    parse_param,
    planned_points,
    run_sweep,
)

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "delay_sweep.py"


def test_parse_and_expand_grid():
    delay = parse_param("channel.delay_s=0,0.05,0.5")
    enabled = parse_param("passivity.enabled=true,false")
    assert delay.values == [0, 0.05, 0.5] and enabled.values == [True, False]
    lists = parse_param("vehicle.initial_position_m=[0, 0, 0.1],[1, 0, 0.1]")
    assert lists.values == [[0, 0, 0.1], [1, 0, 0.1]]
    points = expand_grid([delay, enabled])
    assert len(points) == 6
    assert [p.values for p in points[:2]] == [
        {"channel.delay_s": 0, "passivity.enabled": True},
        {"channel.delay_s": 0, "passivity.enabled": False},
    ]
    assert points[3].overrides() == ["channel.delay_s=0.05", "passivity.enabled=false"]
    assert len({p.key for p in points}) == len({p.slug for p in points}) == 6
    seeded = expand_grid([enabled], seeds=3)
    assert len(seeded) == 6
    assert seeded[2].overrides() == ["passivity.enabled=true", "random_seed=2", "channel.seed=2"]
    linked = parse_param("passivity.enabled+passivity.strategy=[false, tank],[true, tdpa]")
    points = expand_grid([delay, linked])
    assert len(points) == 6
    assert points[1].values == {
        "channel.delay_s": 0, "passivity.enabled": True, "passivity.strategy": "tdpa"
    }  # fmt: skip
    with pytest.raises(ConfigError, match="a list of 2 values"):
        parse_param("passivity.enabled+passivity.strategy=true,[true, tdpa]")
    with pytest.raises(ConfigError, match="--param"):
        parse_param("channel.delay_s")
    with pytest.raises(ConfigError, match="swept twice"):
        expand_grid([delay, delay])
    with pytest.raises(ConfigError, match="--seeds"):
        expand_grid([delay], seeds=0)


CALLS = []


def fake_point(scenario, overrides, out_dir, key, base, *bounds_and_sha):
    """Stands in for a simulation: fails at delay 0.2, else a stable row."""
    CALLS.append(key)
    if "channel.delay_s=0.2" in overrides:
        raise RuntimeError("worker died")
    row = {"key": key, "overrides": overrides, "base_overrides": base, "status": "completed",
           "stable": True, "max_energy_J": 0.1, "passivity_margin_J": 0.5,
           "scenario_sha": bounds_and_sha[-1]}  # fmt: skip
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "result.json").write_text(json.dumps(row))
    return row


@pytest.fixture(scope="module")
def threads_cluster():
    """One in-process Dask cluster (threads) reused by the fake-point sweeps."""
    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                           dashboard_address=":0")  # fmt: skip
    yield cluster.scheduler_address
    cluster.close()


def test_failed_runs_are_recorded_and_sweeps_resume(tmp_path, threads_cluster):
    spec = SweepSpec(
        scenario=None,
        params=[parse_param("channel.delay_s=0,0.1,0.2")],
        out_dir=tmp_path,
        base_overrides=["duration_s=1.0"],
    )
    kw = dict(scheduler=threads_cluster, progress=None, point_fn=fake_point)
    CALLS.clear()
    rows = run_sweep(spec, **kw)
    assert len(CALLS) == 3
    assert [r["status"] for r in rows] == ["completed", "completed", "failed"]
    assert "worker died" in rows[2]["error"]
    with open(tmp_path / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["status"] for r in table] == ["completed", "completed", "failed"]
    assert "failed: RuntimeError: worker died" in (tmp_path / "sweep.md").read_text()
    # Resume: nothing finished is run again (a failure is a finished point by default).
    CALLS.clear()
    assert len(run_sweep(spec, **kw)) == 3 and CALLS == []
    # A wider grid runs only the new point; --retry-failed re-runs the failure.
    spec.params = [parse_param("channel.delay_s=0,0.1,0.2,0.3")]
    CALLS.clear()
    run_sweep(spec, **kw)
    assert CALLS == ["channel.delay_s=0.3"]
    spec.retry_failed = True
    CALLS.clear()
    run_sweep(spec, **kw)
    assert CALLS == ["channel.delay_s=0.2"]
    # Other base settings (e.g. another duration) do not reuse the old results, nor does a
    # changed scenario file.
    spec.base_overrides = ["duration_s=2.0"]
    CALLS.clear()
    run_sweep(spec, **kw)
    assert len(CALLS) == 4
    # ... and keep them: each point's folder is keyed on every setting, duration included, so
    # going back to 1.0 s resumes the earlier points instead of running them again (all but
    # the failed one: retry_failed is still on).
    assert len(list((tmp_path / "points").iterdir())) == 8
    # A reader of the results (a benchmark's table) finds each point's folder as the sweep
    # keyed it, without running it.
    for p in planned_points(spec):
        assert (tmp_path / "points" / p.slug / "result.json").is_file()
    spec.base_overrides = ["duration_s=1.0"]
    CALLS.clear()
    run_sweep(spec, **kw)
    assert CALLS == ["channel.delay_s=0.2"]
    spec.base_overrides = ["duration_s=2.0"]
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("duration_s: 5.0\n")
    spec.scenario = str(scenario)
    CALLS.clear()
    run_sweep(spec, **kw)
    assert len(CALLS) == 4
    scenario.write_text("duration_s: 5.0\nchannel:\n  rate_hz: 500.0\n")
    CALLS.clear()
    run_sweep(spec, **kw)
    assert len(CALLS) == 4


def test_bad_override_is_refused_before_the_cluster_starts(tmp_path):
    spec = SweepSpec(scenario=None, params=[parse_param("channel.delay_s=0,-1")], out_dir=tmp_path)
    with pytest.raises(ConfigError, match="channel.delay_s"):
        run_sweep(spec, progress=None, point_fn=fake_point)


def test_example_two_point_sweep_on_local_cluster(tmp_path):
    """The example script, two grid points of a short real simulation, on a LocalCluster of
    two worker processes; then re-run: everything is resumed."""
    out = tmp_path / "sweep"
    argv = ["--delays", "0,0.3", "--supervisor", "true", "--duration", "1.5", "--out", str(out),
            "--workers", "2"]  # fmt: skip
    rows = runpy.run_path(str(EXAMPLE))["main"](argv)
    assert [r["status"] for r in rows] == ["completed", "completed"]
    for row in rows:
        assert row["stable"], row
        # The supervised slave is passive and the tank stayed above its floor.
        assert row["passivity_margin_J"] >= 0.0
        assert row["tank_min_J"] >= 0.01
        assert row["duration_s"] == pytest.approx(1.5)
    delayed = json.loads(
        next((out / "points").glob("channel.delay_s=0.3*/energy.json")).read_text()
    )
    assert delayed["channel_balance"]["delay_s"] == pytest.approx(0.3)
    for name in ("sweep.csv", "sweep.md", "sweep.png", "delay_table.md", "sweep.json"):
        assert (out / name).stat().st_size > 100
    assert "stable" in (out / "delay_table.md").read_text()
    again = runpy.run_path(str(EXAMPLE))["main"](argv)
    assert [r["wall_time_s"] for r in again] == [r["wall_time_s"] for r in rows]


SCENARIOS_SEEN = []


def scenario_point(scenario, overrides, out_dir, key, base, *bounds_and_sha):
    SCENARIOS_SEEN.append((scenario, tuple(overrides)))
    row = {"key": key, "overrides": overrides, "base_overrides": base, "status": "completed",
           "stable": True, "scenario_sha": bounds_and_sha[-1], "scenario": scenario}  # fmt: skip
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "result.json").write_text(json.dumps(row))
    return row


def test_a_sweep_over_scenario_files(tmp_path, threads_cluster):
    """``--param scenario=A,B``: each point runs its own file with the other fields on top;
    a changed file is re-run, an unchanged one resumed."""
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text("duration_s: 3.0\n")
    b.write_text("duration_s: 4.0\n")
    spec = SweepSpec(
        scenario=None,
        params=[parse_param(f"scenario={a},{b}"), parse_param("map_source=ground_truth")],
        out_dir=tmp_path / "sweep",
        base_overrides=["viewer.record=false"],
    )
    kw = dict(scheduler=threads_cluster, progress=None, point_fn=scenario_point)
    SCENARIOS_SEEN.clear()
    rows = run_sweep(spec, **kw)
    assert sorted(SCENARIOS_SEEN) == [
        (str(a), ("map_source=ground_truth",)),
        (str(b), ("map_source=ground_truth",)),
    ]
    assert [r["status"] for r in rows] == ["completed", "completed"]
    with open(tmp_path / "sweep" / "sweep.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["scenario"] for r in table] == [str(a), str(b)]
    SCENARIOS_SEEN.clear()
    run_sweep(spec, **kw)
    assert SCENARIOS_SEEN == []
    b.write_text("duration_s: 5.0\n")
    run_sweep(spec, **kw)
    assert SCENARIOS_SEEN == [(str(b), ("map_source=ground_truth",))]
    # A bad file is refused before anything runs.
    spec.params[0] = parse_param(f"scenario={a},{tmp_path / 'missing.yaml'}")
    with pytest.raises(ConfigError, match="scenario: got"):
        run_sweep(spec, **kw)


def test_planned_points_name_the_folders_the_sweep_wrote(tmp_path, threads_cluster):
    """What reads a sweep back (e.g. benchmarks/bench_generality.py's table) finds every
    point's folder through ``planned_points``: the same names ``run_sweep`` wrote, keyed on
    every setting."""
    spec = SweepSpec(
        scenario=None,
        params=[parse_param("channel.delay_s=0,0.1")],
        out_dir=tmp_path,
        base_overrides=["duration_s=1.0"],
    )
    run_sweep(spec, scheduler=threads_cluster, progress=None, point_fn=fake_point)
    written = sorted(p.name for p in (tmp_path / "points").iterdir())
    planned = sorted(p.slug for p in planned_points(spec))
    assert planned == written and all(len(name.rsplit("-", 1)[-1]) == 10 for name in planned)
