"""What a sweep runs (no Drake import): the swept fields and their values (``--param``), the
grid of their combinations times the seeds, each grid point's overrides and key, and the
:class:`SweepSpec` (where, with which base settings and stability bounds).

Values are YAML (:func:`hapticnav.common.yaml12.yaml_load`: ``1e-3`` is a number), each given
once; :func:`value_text` writes one back as the overrides and keys carry it.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from hapticnav.common.errors import ConfigError
from hapticnav.common.yaml12 import yaml_load

#: Settings every sweep run gets unless the caller overrides them (no Meshcat recording, no
#: per-run plots: the sweep's cost is the simulations).
DEFAULT_BASE_OVERRIDES = ["viewer.record=false", "logging.plots=false"]
#: Stability bounds (defaults of :class:`SweepSpec`): 5 J is ~13x the kinetic energy of the
#: 0.75 kg vehicle at the 1 m/s command limit; 1 m of vehicle-to-slave error is 20x the
#: tracking error of the default run.
ENERGY_BOUND_J = 5.0
ERROR_BOUND_M = 1.0
#: RMS power through the haptic feedback port, W: the default run exchanges ~0.035 W, a
#: delayed stiff loop's limit cycle ~6 W.
HAPTIC_POWER_BOUND_W = 1.0


@dataclass
class SweepParam:
    """One swept scenario field and its values (parsed as YAML).

    Linked fields: ``field = "a+b"`` sweeps several fields together, each value a list with
    one entry per field (``passivity.enabled+passivity.strategy=[false,tank],[true,tdpa]``),
    for grids that are not full products (named configurations).
    """

    field: str
    values: list

    @property
    def fields(self) -> list[str]:
        return [f.strip() for f in self.field.split("+")]

    def assignments(self, value) -> dict:
        """``{field: value}`` for one of the values."""
        if len(self.fields) == 1:
            return {self.field: value}
        return dict(zip(self.fields, value, strict=True))


def _split_top_level(text: str) -> list[str]:
    """Splits on commas outside brackets/braces (``[1, 2],[3, 4]`` is two values)."""
    parts, depth, current = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += ch
    parts.append(current)
    return [p.strip() for p in parts]


def parse_param(text: str) -> SweepParam:
    """``field=v1,v2,...`` -> :class:`SweepParam` (values are YAML: 0.1, true, [1, 2, 3])."""
    if "=" not in text:
        raise ConfigError(f"--param {text!r}: allowed form: dotted.field=VALUE1,VALUE2,...")
    name, raw = text.split("=", 1)
    name = name.strip()
    if not name:
        raise ConfigError(f"--param {text!r}: empty field name")
    values = []
    for item in _split_top_level(raw):
        if item == "":
            raise ConfigError(f"--param {name}: empty value in {raw!r}")
        try:
            values.append(yaml_load(item))
        except yaml.YAMLError:
            raise ConfigError(f"--param {name}: value {item!r} is not valid YAML") from None
    for i, v in enumerate(values):
        for earlier in values[:i]:
            if _same_value(v, earlier):
                again = (
                    "twice"
                    if value_text(v) == value_text(earlier)
                    else f"after {value_text(earlier)}, the same value"
                )
                raise ConfigError(
                    f"--param {name}: got {value_text(v)} {again}; allowed: each value once "
                    "(a grid point is one run folder)"
                )
    param = SweepParam(name, values)
    n = len(param.fields)
    if n > 1:
        for v in values:
            if not isinstance(v, list) or len(v) != n:
                raise ConfigError(
                    f"--param {name}: got {v!r}; allowed: a list of {n} values, one per field"
                )
    return param


def _same_value(a, b) -> bool:
    """Two swept values that are the same setting: equal numbers (``0`` and ``0.0``), equal
    lists of them, equal anything else (a bool is not a number here: ``true`` is not ``1``)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return float(a) == float(b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def value_text(value) -> str:
    """A swept value as one line of YAML (``0.1``, ``true``, ``[1, 2]``)."""
    text = yaml.safe_dump(value, default_flow_style=True).strip()
    return text[:-4].strip() if text.endswith("...") else text


#: The pseudo-field of ``--param`` whose values are scenario files: each grid point runs its own
#: file (e.g. generated rooms), with the other fields and the base overrides on top.
SCENARIO_FIELD = "scenario"


@dataclass
class GridPoint:
    """One combination of the swept values (and a seed)."""

    values: dict
    seed: int | None = None
    # SHA-256 of the point's resolved scenario (every setting; set by run_sweep).
    settings_sha: str = ""

    @property
    def scenario_file(self) -> str | None:
        """The point's scenario file (the pseudo-field ``scenario``), else None."""
        value = self.values.get(SCENARIO_FIELD)
        return None if value is None else str(value)

    def overrides(self) -> list[str]:
        out = [f"{k}={value_text(v)}" for k, v in self.values.items() if k != SCENARIO_FIELD]
        if self.seed is not None:
            out.append(f"random_seed={self.seed}")
            if "channel.seed" not in self.values:
                out.append(f"channel.seed={self.seed}")
        return out

    @property
    def key(self) -> str:
        parts = [f"{k}={value_text(v)}" for k, v in self.values.items()]
        if self.seed is not None:
            parts.append(f"seed={self.seed}")
        return ",".join(parts)

    @property
    def slug(self) -> str:
        """The point's folder name: its values, then the first 10 digits of
        :attr:`settings_sha` (when set)."""
        base = re.sub(r"[^A-Za-z0-9._=+-]+", "_", self.key.replace(",", "__"))[:170] or "point"
        return f"{base}-{self.settings_sha[:10]}" if self.settings_sha else base


def expand_grid(params: list[SweepParam], seeds: int | None = None) -> list[GridPoint]:
    """Every combination of the values, in order (last parameter fastest), times the seeds."""
    names = [f for p in params for f in p.fields]
    if len(set(names)) != len(names):
        raise ConfigError(f"--param: a field is swept twice ({names}); allowed: each once")
    if seeds is not None and (not isinstance(seeds, int) or seeds < 1):
        raise ConfigError(f"--seeds: got {seeds!r}; allowed: an integer >= 1")
    points = []
    for combo in itertools.product(*[p.values for p in params]):
        values = {}
        for p, v in zip(params, combo, strict=True):
            values.update(p.assignments(v))
        for seed in range(seeds) if seeds else [None]:
            points.append(GridPoint(dict(values), seed))
    return points


@dataclass
class SweepSpec:
    """What to sweep and where."""

    scenario: str | None
    params: list[SweepParam]
    out_dir: Path
    seeds: int | None = None
    # Applied to every run before the grid point's values ("field=value").
    base_overrides: list[str] = field(default_factory=lambda: list(DEFAULT_BASE_OVERRIDES))
    energy_bound_J: float = ENERGY_BOUND_J
    error_bound_m: float = ERROR_BOUND_M
    haptic_power_bound_W: float = HAPTIC_POWER_BOUND_W
    # SHA-256 of the resolved base scenario (set by run_sweep): results of another scenario
    # content are not resumed.
    scenario_sha: str = ""
    # Re-run grid points whose earlier run failed (default: a failure is a finished point).
    retry_failed: bool = False
    # SHA-256 of each resolved scenario file of a ``scenario`` sweep, by point key.
    point_shas: dict = field(default_factory=dict)

    def sha_of(self, point) -> str:
        """The scenario hash a point's result must carry to be resumed."""
        return self.point_shas.get(point.key, self.scenario_sha)
