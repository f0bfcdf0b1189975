"""Shared fixtures."""

import importlib.util
import sys
from pathlib import Path

import pytest

from hapticnav.config.scenario import load_scenario


@pytest.fixture
def make_scenario():
    """Loads the default scenario with ``dotted.field=value`` overrides."""

    def make(*overrides: str):
        return load_scenario(overrides=list(overrides))

    return make


def discrete_step(system, context) -> None:
    """One forced discrete update of ``system`` in ``context`` (all its discrete events)."""
    ds = system.AllocateDiscreteVariables()
    system.CalcForcedDiscreteVariableUpdate(context, ds)
    context.get_mutable_discrete_state().SetFrom(ds)


@pytest.fixture
def step():
    """:func:`discrete_step`: ``step(system, context)`` advances one forced discrete update."""
    return discrete_step


_BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture
def benchmark_module(monkeypatch):
    """``benchmark_module("bench_NAME")``: that script of ``benchmarks/`` imported as a module
    (with ``benchmarks/`` on the path for the ``_report`` beside it), for the duration of the
    test."""

    def load(name: str):
        monkeypatch.syspath_prepend(str(_BENCHMARKS))
        spec = importlib.util.spec_from_file_location(name, _BENCHMARKS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        monkeypatch.setitem(sys.modules, name, module)
        spec.loader.exec_module(module)
        return module

    return load
