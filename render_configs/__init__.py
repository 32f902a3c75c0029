"""Shipped data: this folder is installed as the package synth.data.render_configs (see synth/data/__init__.py)."""
