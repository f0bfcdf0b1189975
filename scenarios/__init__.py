"""The shipped scenarios (package data: ``package://hapticnav/scenarios/...``)."""
