"""``simulate`` and the :class:`Run` it returns: a run folder as Python objects."""

from __future__ import annotations

import importlib
import json
import shutil
import tempfile
import weakref
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hapticnav.api.scenario import load_scenario, override_strings
from hapticnav.common.errors import ConfigError
from hapticnav.common.labels import columns as labelled_columns
from hapticnav.config.scenario import Scenario


@dataclass(frozen=True)
class Log:
    """One logged signal of a run: ``times`` (N,) s and ``values`` (N, k), one column per
    label of ``labels``, in ``unit`` (as in the run's ``signals.json``).

    ``times, values = log`` unpacks it; ``log["z"]`` is the column labelled ``z``.
    """

    name: str
    times: np.ndarray
    values: np.ndarray
    labels: tuple[str, ...]
    unit: str

    def __iter__(self) -> Iterator[np.ndarray]:
        yield self.times
        yield self.values

    def columns(self, *labels: str) -> np.ndarray:
        """The columns ``labels``: (N,) for one, (N, len(labels)) for several; a ``KeyError``
        names the labels there are."""
        return labelled_columns(self.values, self.labels, *labels)

    def __getitem__(self, label: str) -> np.ndarray:
        return self.columns(label)

    def __repr__(self) -> str:
        return f"Log({self.name!r}: {len(self.times)} samples of {list(self.labels)} [{self.unit}])"


class Logs(Mapping):
    """The logged signals of a run by name (``subsystem.port``), each a :class:`Log`.

    ``raw`` holds the arrays as in ``logs.npz`` (``name`` and ``name.time``)."""

    def __init__(self, raw: Mapping[str, np.ndarray], signals: Mapping[str, dict]):
        self.raw = dict(raw)
        self.signals = dict(signals)

    def __getitem__(self, name: str) -> Log:
        if name not in self.signals:
            raise KeyError(f"no signal {name!r}; logged: {sorted(self.signals)}")
        meta = self.signals[name]
        return Log(
            name,
            self.raw[name + ".time"],
            self.raw[name],
            tuple(meta["labels"]),
            meta["unit"],
        )

    def __iter__(self) -> Iterator[str]:
        return iter(self.signals)

    def __len__(self) -> int:
        return len(self.signals)

    def __repr__(self) -> str:
        return f"Logs({len(self)} signals: {', '.join(self.signals)})"


def _read_logs(folder: Path) -> Logs:
    signals = json.loads((folder / "signals.json").read_text())
    with np.load(folder / "logs.npz") as npz:
        raw = {key: npz[key] for key in npz.files}
    return Logs(raw, signals)


class Run:
    """A run: its ``folder`` (the run folder of ``hapticnav simulate``, see
    :mod:`hapticnav.simulation.run`), ``scenario`` (as run), ``metrics`` (``metrics.json``),
    ``logs`` (:class:`Logs`, ``logs.npz`` with ``signals.json``'s labels and units) and
    ``status`` ("completed", "failed", "diverged", "interrupted").

    A run made by :func:`simulate` without ``out`` lives in a temporary folder that the Run
    owns (``temporary`` True): it is deleted by :meth:`close`, at the end of a ``with`` block,
    when the Run is garbage-collected, or at the interpreter's exit. Pass ``out`` to keep it.
    """

    def __init__(
        self,
        folder: str | Path,
        *,
        scenario: Scenario | None = None,
        logs: Logs | None = None,
        temporary: bool = False,
    ):
        self.folder = Path(folder)
        for name in ("metrics.json", "signals.json", "logs.npz"):
            if not (self.folder / name).is_file():
                raise ConfigError(
                    f"run folder: got {str(self.folder)!r}; allowed: a run folder (no {name})"
                )
        self.metrics: dict = json.loads((self.folder / "metrics.json").read_text())
        if scenario is None:
            scenario = load_scenario(self.folder / "scenario.yaml")
        self.scenario: Scenario = scenario
        self.logs: Logs = logs if logs is not None else _read_logs(self.folder)
        self.temporary = temporary
        self._finalizer = (
            weakref.finalize(self, shutil.rmtree, str(self.folder), True) if temporary else None
        )

    @classmethod
    def open(cls, folder: str | Path) -> Run:
        """The run in ``folder`` (written by ``hapticnav simulate``, :func:`simulate`, a sweep
        or a live session); the Run does not own it."""
        return cls(folder)

    @property
    def status(self) -> str:
        """``metrics.json``'s status."""
        return self.metrics.get("status", "unknown")

    def figures(self) -> dict[str, Path]:
        """The PNG figures in the run folder by name (``trajectory``, ``tracking``,
        ``teleop_x``, ``forcefield``, ``map``, ...); see :meth:`plot` to draw them."""
        return {p.stem: p for p in sorted(self.folder.glob("*.png"))}

    def plot(self, out: str | Path | None = None) -> list[Path]:
        """Draws the run's figures from its logs (:mod:`hapticnav.plots`) into ``out`` (default:
        the run folder, replacing the run's own PNGs of the same names) and returns their paths:
        ``trajectory.png``, ``tracking.png``, with teleoperation ``teleop_{x,y,z}.png`` and
        ``energy.png``, with an estimate ``odometry.png``, and ``forcefield.png`` (the paper's
        Fig. 8, on the run's final map from ``map.npz`` when the run has one, else on the
        scenario's ground-truth map)."""
        from hapticnav.plots.forcefield import write_forcefield_plot
        from hapticnav.plots.odometry import write_odometry_plot
        from hapticnav.plots.run import write_plots, write_teleoperation_plots

        folder = Path(out) if out is not None else self.folder
        folder.mkdir(parents=True, exist_ok=True)
        raw = self.logs.raw
        paths = list(write_plots(folder, raw, self.scenario))
        paths += write_teleoperation_plots(folder, raw)
        odometry = write_odometry_plot(folder, raw)
        field = write_forcefield_plot(folder, raw, self.scenario, self._final_map())
        return paths + [p for p in (odometry, field) if p is not None]

    def _final_map(self):
        """The final map of ``map.npz``, or None (the plots then use the ground truth)."""
        from hapticnav.perception.occupancy import load_saved_map

        return load_saved_map(self.folder / "map.npz")

    def export(self, out: str | Path, format: str = "mcap", **options):
        """Exports the run folder to ``out`` in ``format`` (``hapticnav export``:
        :func:`hapticnav.export.export_run`); returns what it returns."""
        try:
            module = importlib.import_module("hapticnav.export")
        except ModuleNotFoundError as e:
            if e.name not in ("hapticnav.export",):
                raise
            raise ConfigError(
                "run.export: this hapticnav has no exporter (hapticnav.export is not "
                "installed); allowed: an installation with `hapticnav export`"
            ) from None
        return module.export_run(self.folder, out, format=format, **options)

    def close(self) -> None:
        """Deletes the folder if the Run owns it (a temporary one); nothing otherwise."""
        if self._finalizer is not None:
            self._finalizer()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def __repr__(self) -> str:
        owned = ", temporary" if self.temporary else ""
        reached = self.metrics.get("duration_s")
        t = f", {reached:g} s" if isinstance(reached, int | float) else ""
        return (
            f"Run({self.status}{t}, {len(self.logs)} signals, folder={str(self.folder)!r}{owned})"
        )


def simulate(
    scenario=None,
    out: str | Path | None = None,
    meshcat=None,
    *,
    overrides=None,
    duration: float | None = None,
    progress: bool = True,
    overwrite: bool = False,
    realtime_rate: float | None = None,
    check: bool = True,
) -> Run:
    """Simulates ``scenario`` as ``hapticnav simulate`` does and returns the :class:`Run`.

    Args:
        scenario: a :class:`~hapticnav.config.scenario.Scenario` or anything
            :func:`~hapticnav.api.scenario.load_scenario` reads (None: the packaged default).
        out: the run folder (new or empty; ``overwrite`` empties a used one). None: a temporary
            folder that the returned Run owns and deletes (:class:`Run`).
        meshcat: a ``pydrake.geometry.Meshcat`` to draw the run in live.
        overrides: ``--set``-style overrides (a list of ``field=VALUE`` or a mapping).
        duration: ``duration_s``, s (an override).
        progress: the progress on stderr (a bar on a terminal, a line per tenth elsewhere).
        realtime_rate: the simulator's target real-time rate (1: real time).
        check: raise when the run did not complete (the default); False returns the Run
            whatever its ``status``.

    Raises:
        ConfigError: a bad scenario, override or ``out``.
        RunFailed, RunInterrupted: the run stopped early (``check``); the exception's ``run``
            is the :class:`Run` of what was logged until then.
    """
    from hapticnav.simulation.run import RunFailed, RunInterrupted, run

    sets = override_strings(overrides)
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, int | float) or duration <= 0:
            raise ConfigError(f"duration: got {duration!r}; allowed: a number of seconds > 0")
        sets.append(f"duration_s={float(duration)!r}")
    if not isinstance(scenario, Scenario) or sets:
        scenario = load_scenario(scenario, overrides=sets)
    else:  # a Scenario object may have been changed in Python since it was loaded
        scenario.validate()
    temporary = out is None
    folder = Path(tempfile.mkdtemp(prefix="hapticnav-run-")) if temporary else Path(out)
    try:
        result = run(
            scenario,
            out_dir=folder,
            progress=progress,
            meshcat=meshcat,
            realtime_rate=realtime_rate,
            overwrite=overwrite,
        )
    except (RunFailed, RunInterrupted) as e:
        e.run = Run(folder, scenario=scenario, temporary=temporary)
        if check:
            raise
        return e.run
    except BaseException:
        if temporary:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    logs = Logs(result.logs, json.loads((result.out_dir / "signals.json").read_text()))
    return Run(result.out_dir, scenario=scenario, logs=logs, temporary=temporary)
