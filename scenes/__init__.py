"""Shipped data: this folder is installed as the package synth.data.scenes (see synth/data/__init__.py)."""
