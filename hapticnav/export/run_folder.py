"""A run folder as plain data for the export (numpy and PyYAML only, no Drake).

:func:`read_run` reads what ``hapticnav simulate`` (or ``hapticnav teleop``) wrote:

- ``logs.npz`` and ``signals.json`` (required): every logged signal with its sample times,
  column labels and unit (:class:`Signal`);
- ``metrics.json`` and ``scenario.yaml`` (optional): the run's figures and the resolved
  scenario, as text and as plain YAML data (:func:`~hapticnav.common.yaml12.yaml_load`: a
  ``!Cylinder`` obstacle's tag as its ``_tag`` key); without them the export says what it leaves out
  (:attr:`RunFolder.notes`);
- ``map.npz`` (``map_source: perception``): the perception's map at the end of the inspection
  period and at the end of the run, the only maps a run keeps (:class:`MapSnapshot`);
- ``camera/`` (``logging.camera_images``): the camera's images (:mod:`hapticnav.export.images`).

Anything unreadable is a one-line :class:`ExportError` naming the file and what is allowed.
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hapticnav.common.errors import ConfigError
from hapticnav.common.npz import read_npz
from hapticnav.common.yaml12 import TAG_KEY, yaml_load
from hapticnav.export.images import read_image_times

#: The files a folder needs to be exported.
REQUIRED_FILES = ("logs.npz", "signals.json")


class ExportError(ConfigError):
    """A run folder, an output path or a format the export cannot use (one line)."""


@dataclass
class Signal:
    """A logged signal: ``name`` (``subsystem.port``), ``labels`` (one per column), ``unit``
    (as in ``signals.json``), ``time`` (N,) s and ``data`` (N, len(labels))."""

    name: str
    labels: list[str]
    unit: str
    time: np.ndarray
    data: np.ndarray


@dataclass
class MapSnapshot:
    """An occupancy map at one time: integer cube ``keys`` (N, 3), ``states`` (N,)
    (:class:`hapticnav.perception.occupancy.CubeState` values), ``cube_size_m``, the time
    ``time_s`` it shows and where it comes from (``source``: ``ground_truth``,
    ``inspection_end`` or ``final``)."""

    source: str
    time_s: float
    keys: np.ndarray
    states: np.ndarray
    cube_size_m: float

    def centers(self) -> np.ndarray:
        """Cube centres (N, 3), m."""
        return (np.asarray(self.keys, float) + 0.5) * self.cube_size_m


@dataclass
class RunFolder:
    """What the export reads of a run folder (:func:`read_run`)."""

    path: Path
    signals: list[Signal]
    metrics: dict | None = None
    scenario_text: str | None = None
    scenario: dict | None = None
    maps: list[MapSnapshot] = field(default_factory=list)
    # 4x4 pose of the camera frame in the vehicle body (the vehicle model's camera frame).
    X_BC: np.ndarray | None = None
    # The camera images the run kept (``camera/``, ``logging.camera_images``): ``[(t s, path)]``.
    images: list = field(default_factory=list)
    # The camera's pinhole intrinsics (``fx, fy, cx, cy, width, height``), with a scenario.
    intrinsics: dict | None = None
    # What the folder lacks and the export therefore leaves out, one line each.
    notes: list[str] = field(default_factory=list)

    def signal(self, name: str) -> Signal | None:
        """The signal ``name``, or None."""
        return next((s for s in self.signals if s.name == name), None)

    @property
    def end_s(self) -> float:
        """The last logged sample time, s (0 without samples)."""
        ends = [float(s.time[-1]) for s in self.signals if len(s.time)]
        return max(ends, default=0.0)


def _run_dir_error(run_dir, why: str) -> ExportError:
    return ExportError(
        f"RUN_DIR: got {str(run_dir)!r} ({why}); allowed: a run folder written by 'hapticnav "
        "simulate', with " + " and ".join(REQUIRED_FILES)
    )


def check_run_dir(run_dir) -> Path:
    """``run_dir`` as a path; :class:`ExportError` unless it is a folder with the
    :data:`REQUIRED_FILES`."""
    path = Path(run_dir)
    if not path.is_dir():
        raise _run_dir_error(run_dir, "not a folder" if path.exists() else "no such folder")
    for name in REQUIRED_FILES:
        if not (path / name).is_file():
            raise _run_dir_error(run_dir, f"no {name}")
    return path


def read_run(run_dir) -> RunFolder:
    """The run folder ``run_dir`` (see the module docstring); :class:`ExportError` if it is not
    one or its logs cannot be read."""
    path = check_run_dir(run_dir)
    meta = _read_json(path / "signals.json", "signals.json")
    if not isinstance(meta, dict):
        raise ExportError(
            f"{path / 'signals.json'}: got a {type(meta).__name__}; allowed: an object "
            "{signal: {labels, unit}}"
        )
    logs = _load_npz(path / "logs.npz")
    run = RunFolder(path=path, signals=[_signal(name, entry, logs) for name, entry in meta.items()])
    if (path / "metrics.json").is_file():
        run.metrics = _read_json(path / "metrics.json", "metrics.json")
    else:
        run.notes.append("no metrics.json: the MCAP has no metrics metadata")
    if (path / "scenario.yaml").is_file():
        run.scenario_text = (path / "scenario.yaml").read_text()
        try:
            run.scenario = yaml_load(run.scenario_text)
        except (yaml.YAMLError, ConfigError) as e:
            first = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise ExportError(
                f"{path / 'scenario.yaml'}: unreadable ({first}); allowed: the scenario.yaml "
                "written by 'hapticnav simulate'"
            ) from None
        if not isinstance(run.scenario, dict):
            raise ExportError(f"{path / 'scenario.yaml'}: not a mapping; allowed: a scenario")
        run.X_BC = _camera_pose(run.scenario, path, run.notes)
        run.intrinsics = _intrinsics(run.scenario)
    else:
        run.notes.append("no scenario.yaml: no map, room or camera frame in the export")
    run.maps = _maps(run)
    run.images = read_image_times(path)
    return run


def _intrinsics(scenario: dict) -> dict | None:
    from hapticnav.perception.camera_model import CameraIntrinsics

    camera = scenario.get("camera") or {}
    try:
        width, height = int(camera["width_px"]), int(camera["height_px"])
        k = CameraIntrinsics.from_fov(width, height, camera["fov_x_deg"], camera["fov_y_deg"])
    except (KeyError, TypeError, ValueError):
        return None
    return {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": width, "height": height}


def _read_json(path: Path, name: str):
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ExportError(
            f"{path}: unreadable ({type(e).__name__}); allowed: the {name} written by "
            "'hapticnav simulate'"
        ) from None


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        return read_npz(path)
    except ValueError as e:
        raise ExportError(
            f"{path}: unreadable ({e}); allowed: the logs.npz written by 'hapticnav simulate'"
        ) from None


def _signal(name: str, entry, logs: dict) -> Signal:
    where = f"logs.npz: signal {name}"
    if not isinstance(entry, dict) or not isinstance(entry.get("labels"), list):
        raise ExportError(
            f"signals.json: signal {name}: got {entry!r}; allowed: {{labels: [...], unit: ...}}"
        )
    if name not in logs or name + ".time" not in logs:
        missing = name if name not in logs else name + ".time"
        raise ExportError(
            f"{where}: {missing} is missing; allowed: every signal of signals.json with its "
            "sample times"
        )
    data, time = np.asarray(logs[name]), np.asarray(logs[name + ".time"])
    labels = [str(label) for label in entry["labels"]]
    if data.ndim == 1:
        data = data.reshape(-1, 1)
    if data.ndim != 2 or time.ndim != 1 or len(data) != len(time) or data.shape[1] != len(labels):
        raise ExportError(
            f"{where}: shape {data.shape} with times {time.shape} and {len(labels)} labels; "
            "allowed: (N, labels) samples and (N,) times"
        )
    if not np.issubdtype(data.dtype, np.number) or not np.issubdtype(time.dtype, np.number):
        raise ExportError(f"{where}: not numeric ({data.dtype}); allowed: numbers")
    return Signal(name, labels, str(entry.get("unit", "")), time.astype(float), data.astype(float))


def _maps(run: RunFolder) -> list[MapSnapshot]:
    """The maps a run keeps: the oracle's (constant) or ``map.npz``'s two snapshots."""
    scenario = run.scenario
    if scenario is None:
        return []
    source = scenario.get("map_source", "ground_truth")
    if source == "ground_truth":
        return [_oracle_map(scenario)]
    path = run.path / "map.npz"
    if not path.is_file():
        run.notes.append(f"map_source {source} but no map.npz: no map in the export")
        return []
    arrays = _load_npz(path)
    cube = float(arrays.get("cube_size_m", math.nan))
    maps = []
    times = {"inspection": float(arrays.get("inspection_end_s", math.nan)), "final": run.end_s}
    for label, source_name in (("inspection", "inspection_end"), ("final", "final")):
        if f"{label}_keys" in arrays and f"{label}_states" in arrays:
            t = min(times[label], run.end_s)
            keys = np.asarray(arrays[f"{label}_keys"], np.int64).reshape(-1, 3)
            states = np.asarray(arrays[f"{label}_states"]).reshape(-1)
            maps.append(MapSnapshot(source_name, t, keys, states, cube))
    return maps


def _oracle_map(scenario: dict) -> MapSnapshot:
    """The oracle map a ``map_source: ground_truth`` run flies with (constant over the run)."""
    from hapticnav.perception.occupancy import OccupancyParams
    from hapticnav.world.oracle import ground_truth_map

    occupancy = (scenario.get("perception") or {}).get("occupancy") or {}
    params = OccupancyParams(**occupancy)
    params.validate("perception.occupancy")  # the run folder's file, read back
    occupancy_map = ground_truth_map(scenario_namespace(scenario), params)
    keys, states = occupancy_map.keys_and_states()
    return MapSnapshot("ground_truth", 0.0, keys, states, occupancy_map.cube_size)


def scenario_namespace(scenario: dict):
    """The scenario's room, obstacles, target and reference source as attribute objects (what
    :mod:`hapticnav.world` reads: ``obstacle.shape``, ``.size_m``, ``target.position_m``...)."""
    from types import SimpleNamespace

    obstacles = []
    for entry in scenario.get("obstacles") or []:
        fields = {k: v for k, v in entry.items() if k != TAG_KEY}
        shape = entry.get(TAG_KEY, "!Box").removeprefix("!").lower()
        obstacles.append(SimpleNamespace(shape=shape, **fields))
    target = SimpleNamespace(**(scenario.get("target") or {"enabled": False}))
    room = SimpleNamespace(**(scenario.get("room") or {}))
    reference = scenario.get("reference_source", "teleoperation")
    return SimpleNamespace(
        obstacles=obstacles, target=target, room=room, reference_source=reference
    )


def _camera_pose(scenario: dict, run_dir: Path, notes: list[str]) -> np.ndarray | None:
    """``X_BC`` of the vehicle model's ``camera_optical`` frame (its SDF ``<pose>``)."""
    from hapticnav.config.resources import resolve_path
    from hapticnav.world.geometry import rotation_rpy_deg

    model = (scenario.get("vehicle") or {}).get("model")
    try:
        sdf = resolve_path(model, run_dir) if model else None
        root = ET.parse(sdf).getroot() if sdf is not None else None
    except (ConfigError, OSError, ET.ParseError) as e:
        notes.append(f"vehicle.model {model!r} unreadable ({type(e).__name__}): no camera frame")
        return None
    frame = None if root is None else root.find(".//frame[@name='camera_optical']")
    pose = None if frame is None else frame.find("pose")
    if pose is None or not (pose.text or "").split():
        notes.append(f"vehicle.model {model!r} has no camera_optical frame: no camera frame")
        return None
    values = [float(v) for v in pose.text.split()]
    X = np.eye(4)
    X[:3, :3] = rotation_rpy_deg(np.degrees(values[3:6]))
    X[:3, 3] = values[:3]
    return X
