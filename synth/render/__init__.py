"""Mitsuba, the one renderer backend: variant selection, the scene compiler, the light passes and
the exact ground-truth pass. Nothing here imports the camera stages."""
