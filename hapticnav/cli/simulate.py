"""``hapticnav simulate [SCENARIO] [--out DIR] [--overwrite] [--duration S]
[--set FIELD=VALUE ...] [--meshcat] [--realtime] [--foxglove[=PORT]] [--no-record] [--quiet]``:
run a scenario and write a run folder.

Exit codes: 0 completed; 1 failed or diverged (a health monitor or an error: the cause is
printed in one line, the logs are kept); 2 bad input (one line); 130 / 143 / 129 interrupted
by SIGINT / SIGTERM / SIGHUP (the run folder is written with what was logged). The summary of a
completed run gives its final distance to the target and whether the target was reached (the
stop at the vision force's safety distance; a completed run may end metres away) and names
every injected fault that never acted (scheduled at or after the run's end)."""

from __future__ import annotations

import sys
from pathlib import Path

from hapticnav.analysis.outcome import STOP_TOLERANCE_M
from hapticnav.cli._common import (
    add_foxglove_argument,
    add_scenario_argument,
    add_set_argument,
    default_out,
    load,
    say,
)
from hapticnav.simulation.run import RunFailed, RunInterrupted, faults_not_acted, run
from hapticnav.viz.recording import new_meshcat


def add_parser(sub) -> None:
    sim = sub.add_parser("simulate", help="run a scenario and write a run folder")
    add_scenario_argument(sim)
    sim.add_argument(
        "--out", help="run folder, new or empty (default: runs/<scenario>-<date-time>)"
    )
    sim.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the earlier run in --out (only a run folder holding nothing but its "
        "run's files)",
    )
    sim.add_argument("--duration", type=float, help="override duration_s, s")
    add_set_argument(
        sim, "override any scenario field, e.g. --set low_level_controller.rate_hz=250"
    )
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.add_argument(
        "--meshcat", action="store_true", help="serve the Meshcat scene live (URL printed)"
    )
    sim.add_argument("--realtime", action="store_true", help="pace the simulation to real time")
    add_foxglove_argument(sim)
    sim.add_argument(
        "--no-record",
        action="store_true",
        help="do not record meshcat.html (same as --set viewer.record=false)",
    )


def run_command(args) -> int:
    scenario = load(args)
    out = Path(args.out) if args.out else default_out(args)
    meshcat = None
    if args.meshcat:
        meshcat = new_meshcat()
        say(f"meshcat: {meshcat.web_url()}")
    try:
        result = run(
            scenario,
            out_dir=out,
            progress=not args.quiet,
            meshcat=meshcat,
            realtime_rate=1.0 if args.realtime else None,
            overwrite=args.overwrite,
        )
    except RunFailed as e:
        say(f"hapticnav: {e}", file=sys.stderr)
        return 1
    except RunInterrupted as e:
        say(f"hapticnav: {e}", file=sys.stderr)
        return 128 + e.signum
    m = result.metrics
    say(f"run folder: {result.out_dir}")
    for key in ("duration_s", "real_time_factor", "min_clearance_m", "collisions"):
        if key in m:
            say(f"  {key}: {m[key]:.4g}" if isinstance(m[key], float) else f"  {key}: {m[key]}")
    if "target_reached" in m:  # a completed run is not a done task: say where it stopped
        verdict = "reached" if m["target_reached"] else "NOT reached"
        say(
            f"  final_target_distance_m: {m['final_target_distance_m']:.3f} (target {verdict}: "
            f"the stop is {scenario.vision_force.safety_distance_m:g} +- {STOP_TOLERANCE_M:g} m)"
        )
    for line in faults_not_acted(m):
        say(f"  {line}")
    if meshcat is not None and sys.stdin.isatty():
        input(f"meshcat: {meshcat.web_url()} holds the scene (and its replay); Enter to exit ")
    return 0
