"""The vehicle model and the textures (package data: ``package://hapticnav/models/...``)."""
