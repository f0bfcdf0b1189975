"""Shared fixtures."""

import pytest

from hapticnav.config.scenario import load_scenario


@pytest.fixture
def make_scenario():
    """Loads the default scenario with ``dotted.field=value`` overrides."""

    def make(*overrides: str):
        return load_scenario(overrides=list(overrides))

    return make
