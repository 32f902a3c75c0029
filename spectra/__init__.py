"""Shipped data: this folder is installed as the package synth.data.spectra (see synth/data/__init__.py)."""
