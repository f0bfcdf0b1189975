"""Shared fixtures."""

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
