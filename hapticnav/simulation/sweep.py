"""Parameter sweeps: a grid of full simulations on Dask, tabulated and plotted.

``hapticnav sweep SCENARIO --param channel.delay_s=0,0.1,0.5 --param passivity.enabled=true,false``
runs every combination of the values (times ``--seeds N`` seeds; the pseudo-field ``scenario``
sweeps scenario files, e.g. generated rooms), each a complete
:func:`hapticnav.simulation.run.run` in its own run folder, and tabulates per grid point its
stability, passivity, transparency and the supervisor's activity.

Folder layout (``--out DIR``): ``points/<point>/`` (a run folder + ``result.json``),
``sweep.csv``, ``sweep.md``, ``sweep.png``, ``sweep.json`` (the grid). Results are written as
each run finishes, so an interrupted sweep keeps what finished; re-running the same command
skips the grid points whose ``result.json`` matches (same overrides, base settings and resolved
scenario content); a
failed run is a row with its error and does not stop the others.

Dask: an embedded ``LocalCluster`` (one single-threaded worker process per core by default) or
``scheduler=ADDRESS`` for an existing cluster (its workers must have hapticnav installed and
see the same paths).

The parts, one reason to change each: :mod:`~hapticnav.simulation.sweep_spec` (what to sweep: the
values, the grid, the keys), :mod:`~hapticnav.simulation.sweep_point` (one point on a worker:
its run and what it measures), :mod:`~hapticnav.simulation.sweep_tables` (the tables and the
plot) and this module (the run of the grid: planned and checked points, the folder, resumption,
Dask). Their public names are importable from here too.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path

from hapticnav.common.errors import ConfigError
from hapticnav.common.paths import entry_names, writable_folder
from hapticnav.config.scenario import dump_scenario, load_scenario
from hapticnav.simulation.sweep_point import jsonable, run_point
from hapticnav.simulation.sweep_spec import (
    DEFAULT_BASE_OVERRIDES,
    ENERGY_BOUND_J,
    ERROR_BOUND_M,
    HAPTIC_POWER_BOUND_W,
    SCENARIO_FIELD,
    GridPoint,
    SweepParam,
    SweepSpec,
    expand_grid,
    parse_param,
)
from hapticnav.simulation.sweep_tables import (
    COLUMNS,
    markdown_table,
    pivot_table,
    stability_cell,
    write_sweep_plot,
    write_tables,
)


def settings_sha(scenario) -> str:
    """The hash a grid point is keyed on: every setting of its resolved scenario (the folder it
    was loaded from excluded). A point's folder is ``points/<values>-<first 10 digits>``."""
    scenario.base_dir = ""
    return hashlib.sha256(dump_scenario(scenario).encode()).hexdigest()


def _finished(path: Path, point: GridPoint, spec: SweepSpec) -> dict | None:
    result = path / "result.json"
    if not result.is_file():
        return None
    try:
        row = json.loads(result.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if row.get("key") != point.key or row.get("base_overrides") != list(spec.base_overrides):
        return None
    if row.get("scenario_sha") != spec.sha_of(point):  # the scenario file changed since
        return None
    if row.get("settings_sha", "") != point.settings_sha:  # another setting of this point
        return None
    if row.get("status") == "failed" and spec.retry_failed:
        return None
    return row


def planned_points(spec: SweepSpec) -> list[GridPoint]:
    """The grid of ``spec``, each point validated and keyed on every setting of its resolved
    scenario (duration included): its folder is ``points/<values>-<hash of the settings>``, so
    a sweep re-run with another setting runs new points beside the earlier ones instead of
    overwriting them. Raises ConfigError (one line) for the first bad point."""
    points = expand_grid(spec.params, spec.seeds)
    base_scenario = load_scenario(spec.scenario, overrides=list(spec.base_overrides))
    spec.scenario_sha = hashlib.sha256(dump_scenario(base_scenario).encode()).hexdigest()
    seen: dict[str, GridPoint] = {}
    for p in points:
        sc = load_scenario(
            p.scenario_file or spec.scenario, overrides=list(spec.base_overrides) + p.overrides()
        )
        if p.scenario_file is not None:
            spec.point_shas[p.key] = hashlib.sha256(dump_scenario(sc).encode()).hexdigest()
        p.settings_sha = settings_sha(sc)
        same = seen.setdefault(p.settings_sha, p)
        if same is not p:
            raise ConfigError(
                f"--param: grid points {same.key!r} and {p.key!r} are the same run (every "
                "setting of their scenarios is equal); allowed: distinct values"
            )
    return points


def run_sweep(
    spec: SweepSpec,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    processes: bool = True,
    progress=print,
    point_fn=None,
) -> list[dict]:
    """Runs the grid of ``spec`` on Dask; returns one row per grid point (in grid order).

    Args:
        spec: the sweep.
        scheduler: address of an existing Dask scheduler (else an embedded LocalCluster).
        workers: LocalCluster workers (default: all cores).
        processes: LocalCluster workers are processes (default; each simulation holds the GIL)
            or threads of this process.
        progress: called with one line per event (``print`` by default; None: silent).
        point_fn: what runs one grid point (default :func:`run_point`, same signature).
    """
    say = progress or (lambda *_: None)
    points = planned_points(spec)
    out = prepare_sweep_folder(spec.out_dir)
    writable_folder(out / "points", given=out)
    (out / "sweep.json").write_text(
        json.dumps(
            {
                "scenario": spec.scenario,
                "params": [{"field": p.field, "values": p.values} for p in spec.params],
                "seeds": spec.seeds,
                "base_overrides": spec.base_overrides,
                "scenario_sha": spec.scenario_sha,
                "energy_bound_J": spec.energy_bound_J,
                "error_bound_m": spec.error_bound_m,
                "haptic_power_bound_W": spec.haptic_power_bound_W,
                "points": [p.key for p in points],
            },
            indent=1,
        )
        + "\n"
    )
    rows: dict[str, dict] = {}
    todo = []
    for p in points:
        row = _finished(out / "points" / p.slug, p, spec)
        if row is not None:
            rows[p.key] = row
        else:
            todo.append(p)
    say(f"sweep: {len(points)} grid points, {len(points) - len(todo)} already done, "
        f"{len(todo)} to run -> {out}")  # fmt: skip
    if todo:
        fn = point_fn or run_point
        _run_on_dask(spec, points, todo, rows, out, scheduler, workers, processes, say, fn)
    ordered = [rows[p.key] for p in points if p.key in rows]
    write_tables(out, spec, points, ordered)
    return ordered


#: The files a sweep writes at the top of its folder (beside ``points/``).
SWEEP_FILES = ("sweep.json", "sweep.csv", "sweep.md", "sweep.png")


def _is_sweep_grid(path: Path) -> bool:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(data, dict) and isinstance(data.get("points"), list)


def prepare_sweep_folder(out_dir: str | Path) -> Path:
    """Creates ``out_dir`` for a sweep and checks that the sweep replaces no file it did not
    write: the folder is new, or holds none of :data:`SWEEP_FILES`, or holds an earlier sweep
    (its ``sweep.json`` grid), which the sweep resumes and whose tables it rewrites. Other files
    in the folder (a script, notes) are left as they are; the grid points' run folders under
    ``points/`` are guarded by their own markers (:mod:`hapticnav.simulation.folder`).

    Raises:
        ConfigError: ``out_dir`` is unusable (:func:`writable_folder`), or holds files of a
            sweep's names that no sweep wrote (named, nothing replaced).
    """
    out = writable_folder(out_dir)
    taken = [name for name in SWEEP_FILES if (out / name).exists()]
    if taken and not _is_sweep_grid(out / "sweep.json"):
        raise ConfigError(
            f"--out: got {str(out)!r}; allowed: a folder without {', '.join(SWEEP_FILES)}, or "
            f"an earlier sweep's folder (its sweep.json grid); this one holds "
            f"{entry_names(taken)}, which no sweep wrote: nothing in it is replaced"
        )
    return out


#: How long the sweep waits for the scheduler of ``--scheduler`` to answer, s.
SCHEDULER_TIMEOUT_S = 10.0


def connect_scheduler(address: str, timeout_s: float | None = None):
    """A Dask ``Client`` of the scheduler at ``address``; ConfigError (one line, naming the
    address) when it does not answer within ``timeout_s`` (default
    :data:`SCHEDULER_TIMEOUT_S`) or is not an address."""
    from dask.distributed import Client

    timeout_s = SCHEDULER_TIMEOUT_S if timeout_s is None else timeout_s
    try:
        return Client(address, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError, TypeError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise ConfigError(
            f"--scheduler: got {address!r}; allowed: the address of a running Dask scheduler "
            f"(tcp://host:port) that answers within {timeout_s:g} s ({why})"
        ) from None


def _run_on_dask(spec, points, todo, rows, out, scheduler, workers, processes, say, fn) -> None:
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if scheduler:
        client = connect_scheduler(scheduler)
    else:
        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=processes, dashboard_address=":0"
        )
        client = Client(cluster)
    say(f"sweep: dask {'scheduler ' + scheduler if scheduler else 'LocalCluster'} with "
        f"{len(client.scheduler_info().get('workers', {}))} workers")  # fmt: skip
    try:
        futures = {}
        for p in todo:
            fut = client.submit(
                fn,
                p.scenario_file or spec.scenario,
                p.overrides(),
                str((out / "points" / p.slug).resolve()),
                p.key,
                list(spec.base_overrides),
                spec.energy_bound_J,
                spec.error_bound_m,
                spec.haptic_power_bound_W,
                spec.sha_of(p),
                key=f"hapticnav-sweep-{p.slug}-{time.time_ns()}",
                pure=False,
            )
            futures[fut] = p
        start = time.perf_counter()
        for i, fut in enumerate(as_completed(futures), start=1):
            p = futures[fut]
            try:
                row = fut.result()
            except Exception as e:  # noqa: BLE001 - a lost worker etc.: recorded, not fatal
                row = {"key": p.key, "overrides": p.overrides(), "status": "failed",
                       "stable": False, "base_overrides": list(spec.base_overrides),
                       "scenario_sha": spec.sha_of(p),
                       "error": f"{type(e).__name__}: {e}"}  # fmt: skip
                path = out / "points" / p.slug
                path.mkdir(parents=True, exist_ok=True)
                (path / "result.json").write_text(json.dumps(jsonable(row), indent=1) + "\n")
            # Keyed on every setting of the point (its folder's name carries the same hash).
            row["settings_sha"] = p.settings_sha
            path = out / "points" / p.slug
            path.mkdir(parents=True, exist_ok=True)
            (path / "result.json").write_text(json.dumps(jsonable(row), indent=1) + "\n")
            rows[p.key] = row
            ordered = [rows[q.key] for q in points if q.key in rows]
            write_tables(out, spec, points, ordered, plots=False)
            wall = time.perf_counter() - start
            verdict = "stable" if row.get("stable") else "UNSTABLE"
            error = f" ({row['error']})" if row.get("error") else ""
            say(f"[{i}/{len(todo)}] {p.key}: {row.get('status')} {verdict}{error} [{wall:.0f} s]")
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def main_progress(line: str) -> None:
    """Progress printer for the CLI (stderr, flushed)."""
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


__all__ = [
    "COLUMNS",
    "DEFAULT_BASE_OVERRIDES",
    "ENERGY_BOUND_J",
    "ERROR_BOUND_M",
    "HAPTIC_POWER_BOUND_W",
    "SCENARIO_FIELD",
    "SCHEDULER_TIMEOUT_S",
    "SWEEP_FILES",
    "GridPoint",
    "SweepParam",
    "SweepSpec",
    "connect_scheduler",
    "expand_grid",
    "main_progress",
    "markdown_table",
    "parse_param",
    "pivot_table",
    "planned_points",
    "prepare_sweep_folder",
    "run_point",
    "run_sweep",
    "settings_sha",
    "stability_cell",
    "write_sweep_plot",
    "write_tables",
]
