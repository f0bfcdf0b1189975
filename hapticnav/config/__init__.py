"""The scenario: one YAML file loaded into typed dataclasses, validated with one-line errors
(:mod:`~hapticnav.config.scenario`), and where the packaged models and scenarios are
(:mod:`~hapticnav.config.resources`)."""
