"""Generality benchmark: the paper's experiment in procedural rooms, on both maps.

Generates ``--seeds`` rooms (``hapticnav scenario generate --seed N``: room size, K boxes and
cylinders with real-photograph textures, a photograph as the target on the +x wall, an operator
schedule of the paper's four periods derived from the layout) and runs them as one
``hapticnav sweep`` on Dask over ``--param scenario=<the files>`` and
``--param map_source=<--maps>``, every scenario default unchanged. Then tabulates, per room and
map, success (zero collisions, minimum clearance >= 0.10 m, final distance 0.50 +- 0.05 m,
on the camera's map the target within 0.10 m, on the vehicle's own odometry its ATE <= 5 cm),
the map's precision and recall, the target error and the stop distance (the distance to the
target when the vehicle came to rest for good in the hands-off period), and lists the
failures with their seeds.

The sweep resumes: re-running with the same ``--out`` skips finished points, so the oracle map
can be run first (``--maps ground_truth``) and the camera's map added later. ``--set
FIELD=VALUE`` (repeatable) changes a setting of every room, e.g. the vehicle's own odometry
(``--set odometry.pose_source=visual_odometry``); the table then adds the odometry's ATE and a
room succeeds only with ATE <= 5 cm.

``--textures-source NAME[,NAME...]`` textures the rooms with the photographs a package ships
(:mod:`hapticnav.world.texture_sources`: scikit-image's default set and its other photographs,
scikit-learn's, PyWavelets', mahotas'; ``pip install 'hapticnav[bench]'``): the same seeds'
rooms once per source, and a table of the camera map's precision and recall per source (and
the recall over the surface cubes seen within 75 deg of square-on: the sides of obstacles seen
edge-on are in the recall but rarely mappable).
``--map-only`` stops each run at the end of the inspection period (29.5 s, where the map is
scored), for the map's figures alone at about 60 % of a full run's cost: success and the stop
distance are then not judged.

    python benchmarks/bench_generality.py --seeds 20 --maps ground_truth --out runs/generality
    python benchmarks/bench_generality.py --seeds 20 --maps ground_truth,perception \
        --out runs/generality --workers 2
    python benchmarks/bench_generality.py --seeds 3 --maps perception --map-only \
        --textures-source skimage,skimage-unpicked,scikit-learn,pywavelets,mahotas \
        --out runs/map-recall --workers 2

The tables go to ``--out`` (``generality.md``, ``.json``, ``.png``) and, with ``--write-docs``,
into this benchmark's section of docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import _report
import numpy as np

from hapticnav.analysis.map import evaluate_map
from hapticnav.analysis.outcome import MIN_CLEARANCE_M, STOP_TOLERANCE_M, missed_targets
from hapticnav.analysis.perception import camera_poses, inspection_end_s
from hapticnav.cli.scenario import write_generated
from hapticnav.common.errors import ConfigError
from hapticnav.common.run_schema import TRUTH_LOG
from hapticnav.common.yaml12 import yaml_load
from hapticnav.config.scenario import load_scenario
from hapticnav.export.run_folder import _camera_pose
from hapticnav.perception.occupancy import load_saved_map
from hapticnav.simulation.sweep import (
    DEFAULT_BASE_OVERRIDES,
    SweepParam,
    SweepSpec,
    planned_points,
    run_sweep,
)
from hapticnav.teleop.forcefield import VisionForceParams
from hapticnav.world.texture_sources import TEXTURE_SOURCES, collect

#: Success: the paper experiment's outcome targets (hapticnav.analysis.outcome) but the map's,
#: which a room's table shows beside them.
#: The vehicle is at rest below this speed, m/s.
REST_SPEED_M_PER_S = 0.05


def stop_distance(run_dir: Path, scenario_target, hands_off_from_s: float) -> float:
    """Distance to the target where the vehicle came to rest for good after
    ``hands_off_from_s`` (nan if it never did)."""
    with np.load(run_dir / "logs.npz") as logs:
        t = logs["plant.vehicle_state.time"]
        x = logs["plant.vehicle_state"]
    speed = np.linalg.norm(x[:, 10:13], axis=1)
    after = t >= hands_off_from_s
    moving = np.flatnonzero(after & (speed >= REST_SPEED_M_PER_S))
    i = moving[-1] + 1 if len(moving) else int(np.argmax(after))
    if i >= len(t):
        return math.nan
    return float(np.linalg.norm(x[i, 4:7] - np.asarray(scenario_target)))


def _row(seed, map_source, point_dir: Path, scenario, map_only: bool = False) -> dict:
    metrics_path = point_dir / "metrics.json"
    row = {"seed": seed, "map": map_source, "status": "missing"}
    if not metrics_path.is_file():
        return row
    m = json.loads(metrics_path.read_text())
    last_hands_on = max(s.t_end_s for s in scenario.operator.segments if s.hand_on)
    row.update(
        status=m.get("status", "?"),
        collisions=int(m.get("collisions", -1)),
        min_clearance_m=float(m.get("min_clearance_m", math.nan)),
        final_distance_m=float(m.get("final_target_distance_m", math.nan)),
        map_precision=m.get("map_precision"),
        map_recall=m.get("map_recall"),
        target_error_m=m.get("target_error_m"),
        ate_m=m.get("odometry_ate_m"),
        vo_map_scale=m.get("vo_map_scale"),
        pose_source=scenario.odometry.pose_source,
    )
    if map_source == "perception":
        try:
            row["map_recall_square_on"] = recall_seen_within(point_dir, scenario, SQUARE_ON_DEG)
        except (OSError, KeyError, ValueError):
            row["map_recall_square_on"] = math.nan
    if map_only:  # stopped at the end of the inspection: no outcome to judge, but the run's
        if row["status"] != "completed":  # a run that did not get there is a failure
            error = m.get("error") or m.get("monitor") or "no cause recorded"
            row.update(stop_distance_m=math.nan, success=False, why=f"{row['status']}: {error}")
        else:
            row.update(stop_distance_m=math.nan, success=None, why="")
        return row
    try:
        row["stop_distance_m"] = stop_distance(point_dir, scenario.target.position_m, last_hands_on)
    except (OSError, KeyError):
        row["stop_distance_m"] = math.nan
    reasons = missed_targets(
        m,
        safety_distance_m=scenario.vision_force.safety_distance_m,
        judge_ate=row["pose_source"] == "visual_odometry",
        judge_map=False,
        judge_target=map_source == "perception",
    )
    row["success"] = not reasons
    row["why"] = ", ".join(reasons)
    return row


#: The source table's second recall: of the surface cubes seen at most this far from square-on
#: (the recall counts a cube seen at any angle up to 90 deg; the sides of a cylinder or a box
#: seen edge-on, on which LK and triangulation rarely succeed, weigh in the first).
SQUARE_ON_DEG = 75.0


def recall_seen_within(point_dir: Path, scenario, max_incidence_deg: float) -> float:
    """The map recall of a finished run at the end of its inspection over the surface cubes
    the camera saw at most ``max_incidence_deg`` from their normal (NaN without a map)."""
    occupancy = load_saved_map(point_dir / "map.npz", "inspection")
    if occupancy is None:
        return math.nan
    X_BC = _camera_pose(yaml_load((point_dir / "scenario.yaml").read_text()), point_dir, [])
    with np.load(point_dir / "logs.npz") as logs:
        t, x = logs[TRUTH_LOG + ".time"], logs[TRUTH_LOG]
    poses = camera_poses(x[t <= inspection_end_s(scenario) + 1e-9], X_BC)
    scores = evaluate_map(
        occupancy,
        scenario,
        poses,
        scenario.camera.intrinsics(),
        max_incidence_deg=max_incidence_deg,
    )
    return float(scores["map_recall"])


def _fmt(v, digits=3):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return "-" if not math.isfinite(v) else f"{v:.{digits}f}"
    return str(v)


def tabulate(rows: list[dict], out: Path) -> str:
    ate = any(r.get("pose_source") == "visual_odometry" for r in rows)
    sources = len({r.get("textures") for r in rows}) > 1
    lines = [
        "| seed |" + (" textures |" if sources else "") + " map | success | collisions | min "
        "clearance m | final distance m | stop distance m | map precision | map recall | target "
        "error m |" + (" ATE m | map scale |" if ate else ""),
        "|---|---|---|---|---|---|---|---|---|---|" + ("---|" if sources else "")
        + ("---|---|" if ate else ""),
    ]  # fmt: skip
    for r in rows:
        if r["status"] == "missing":
            continue
        lines.append(
            f"| {r['seed']} |"
            + (f" {r.get('textures')} |" if sources else "")
            + f" {r['map']} | {_fmt(r['success'])} | {r['collisions']} | "
            f"{_fmt(r['min_clearance_m'])} | {_fmt(r['final_distance_m'])} | "
            f"{_fmt(r['stop_distance_m'])} | {_fmt(r.get('map_precision'))} | "
            f"{_fmt(r.get('map_recall'))} | {_fmt(r.get('target_error_m'))} |"
            + (f" {_fmt(r.get('ate_m'))} | {_fmt(r.get('vo_map_scale'))} |" if ate else "")
        )
    summary = ["", "| map | runs | success | rate |", "|---|---|---|---|"]
    for map_source in sorted({r["map"] for r in rows}):
        done = [r for r in rows if r["map"] == map_source and r["status"] != "missing"]
        judged = [r for r in done if r["success"] is not None]  # --map-only: completed runs
        ok = sum(bool(r["success"]) for r in judged)  # are not judged
        rate = f"{100.0 * ok / len(judged):.0f} %" if judged else "-"
        summary.append(f"| {map_source} | {len(done)} | {ok if judged else '-'} | {rate} |")
    failures = [r for r in rows if r["status"] != "missing" and r["success"] is False]
    fail_lines = ["", "Failures:" if failures else "Failures: none."]
    fail_lines += [
        f"- seed {r['seed']} ({r.get('textures') + ', ' if sources else ''}{r['map']}): {r['why']}"
        for r in failures
    ]
    text = "\n".join(summary + [""] + lines + fail_lines) + "\n"
    (out / "generality.md").write_text(text)
    (out / "generality.json").write_text(json.dumps(rows, indent=1, default=str) + "\n")
    return text


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    markers = {"ground_truth": ("o", "tab:blue", "oracle map"),
               "perception": ("s", "tab:orange", "camera map")}  # fmt: skip
    for map_source, (marker, color, label) in markers.items():
        done = [r for r in rows if r["map"] == map_source and r["status"] != "missing"]
        if not done:
            continue
        seeds = [r["seed"] for r in done]
        axes[0].scatter(seeds, [r["final_distance_m"] for r in done], marker=marker,
                        color=color, label=label, zorder=3)  # fmt: skip
        axes[1].scatter(seeds, [r["min_clearance_m"] for r in done], marker=marker,
                        color=color, label=label)  # fmt: skip
    stop = VisionForceParams().safety_distance_m
    axes[0].axhspan(stop - STOP_TOLERANCE_M, stop + STOP_TOLERANCE_M, color="0.85",
                    label=f"{stop:.2f} +- {STOP_TOLERANCE_M:.2f} m", zorder=0)  # fmt: skip
    axes[0].set(xlabel="room seed", ylabel="final distance to the target (m)")
    axes[1].axhline(MIN_CLEARANCE_M, color="k", ls="--", label=f"{MIN_CLEARANCE_M:.2f} m")
    axes[1].set(xlabel="room seed", ylabel="minimum clearance (m)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Procedural rooms: the four periods with the defaults")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _nan_stat(stat, values: np.ndarray) -> float:
    """``stat`` (np.nanmean, ...) of ``values``; NaN when none is a number (no warning)."""
    return float(stat(values)) if np.isfinite(values).any() else math.nan


def source_table(rows: list[dict]) -> str:
    """Precision and recall of the camera's map per texture source: mean, min, max over the
    rooms (``map_precision``, ``map_recall`` as defined in docs/design.md, "Metrics"), and the
    recall over the surface cubes seen within :data:`SQUARE_ON_DEG` of square-on."""
    lines = [
        "| textures | map | rooms | precision mean | min | recall mean | min | max | recall "
        f"(seen <= {SQUARE_ON_DEG:g} deg) mean | min |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    keys = sorted({(r["textures"], r["map"]) for r in rows if r["status"] != "missing"})
    for textures, map_source in keys:
        done = [
            r for r in rows
            if r["textures"] == textures and r["map"] == map_source and r["status"] != "missing"
        ]  # fmt: skip
        precision = np.array([np.nan if r["map_precision"] is None else r["map_precision"]
                              for r in done], dtype=float)  # fmt: skip
        recall = np.array([np.nan if r["map_recall"] is None else r["map_recall"] for r in done],
                          dtype=float)  # fmt: skip
        square_on = np.array([r.get("map_recall_square_on", np.nan) for r in done], dtype=float)
        cells = [
            _nan_stat(np.nanmean, precision), _nan_stat(np.nanmin, precision),
            _nan_stat(np.nanmean, recall), _nan_stat(np.nanmin, recall),
            _nan_stat(np.nanmax, recall),
            _nan_stat(np.nanmean, square_on), _nan_stat(np.nanmin, square_on),
        ]  # fmt: skip
        lines.append(
            f"| {textures} | {map_source} | {len(done)} | "
            + " | ".join(_fmt(c) for c in cells) + " |"
        )  # fmt: skip
    return "\n".join(lines) + "\n"


def _rooms(args, out: Path, seeds: list[int]) -> list[tuple[str, Path]]:
    """``(textures label, scenario file)`` of every room, generated where missing."""
    if args.textures_source and args.textures:
        raise ConfigError(
            f"--textures-source: got {args.textures_source!r} with --textures "
            f"{args.textures!r}; allowed: one of the two"
        )
    if not args.textures_source:
        label = Path(args.textures).name if args.textures else "skimage"
        sources = [(label, args.textures, out / "rooms")]
    else:
        names = [n.strip() for n in args.textures_source.split(",") if n.strip()]
        for name in names:
            if name not in TEXTURE_SOURCES:
                raise ConfigError(
                    f"--textures-source: got {name!r}; allowed: a comma-separated list of "
                    f"{', '.join(TEXTURE_SOURCES)}"
                )
        sources = []
        for name in names:
            folder = out / "textures" / name
            collect(name, folder)
            sources.append((name, str(folder), out / "rooms" / name))
    files = []
    for label, textures, folder in sources:
        for seed in seeds:
            f = folder / f"seed{seed}.yaml"
            if not f.is_file():
                write_generated(seed, args.obstacles, f, textures)
            files.append((label, f.resolve()))
    return files


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20, help="rooms 0..N-1 (default 20)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--obstacles", type=int, default=3)
    p.add_argument("--maps", default="ground_truth,perception",
                   help="comma-separated map sources (default both)")  # fmt: skip
    p.add_argument("--out", default="runs/generality")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--textures", help="folder of photographs (default: scikit-image's)")
    sources = ", ".join(TEXTURE_SOURCES)
    p.add_argument("--textures-source", help=f"comma-separated photograph sets ({sources})")
    p.add_argument("--map-only", action="store_true",
                   help="stop at the end of the inspection: the map's figures only")  # fmt: skip
    p.add_argument("--table-only", action="store_true", help="tabulate what has finished")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="a setting of every room (repeatable)")  # fmt: skip
    args, report = _report.parse(p, __file__, argv)
    out = Path(args.out)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    try:
        rooms = _rooms(args, out, seeds)
    except ConfigError as error:
        print(f"error: {error}")
        return 2
    label_of = {str(f): label for label, f in rooms}
    files = [str(f) for _, f in rooms]
    maps = [m.strip() for m in args.maps.split(",") if m.strip()]
    overrides = list(DEFAULT_BASE_OVERRIDES) + list(args.overrides)
    try:  # a bad --set is named before any run starts
        load_scenario(files[0], overrides=overrides)
    except ConfigError as exc:
        p.error(str(exc))
    if args.map_only:
        end = max(inspection_end_s(load_scenario(f)) for f in files)
        overrides.append(f"duration_s={end}")
    spec = SweepSpec(
        scenario=None,
        params=[SweepParam("scenario", files), SweepParam("map_source", maps)],
        out_dir=out / "sweep",
        base_overrides=overrides,
    )
    if not args.table_only:
        run_sweep(spec, workers=args.workers)
    rows = []
    for point in planned_points(spec):  # the folders run_sweep wrote (keyed on every setting)
        seed = int(Path(point.values["scenario"]).stem.removeprefix("seed"))
        scenario = load_scenario(point.values["scenario"], overrides=list(spec.base_overrides))
        point_dir = out / "sweep" / "points" / point.slug
        row = _row(seed, point.values["map_source"], point_dir, scenario, args.map_only)
        row["textures"] = label_of[point.values["scenario"]]
        rows.append(row)
    missing = [
        f"seed {r['seed']} ({r['textures']}, {r['map']})" for r in rows if r["status"] == "missing"
    ]
    if missing:
        report.note(f"not finished ({len(missing)} of {len(rows)}): {', '.join(missing)}")
    report.note(source_table(rows))
    report.note(tabulate(rows, out))
    plot(rows, out / "generality.png")
    print(f"-> {out / 'generality.md'}, {out / 'generality.png'}")
    report.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
