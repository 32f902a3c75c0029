"""Benchmarks: ``python -m synth.bench`` (``make bench``); sections in :mod:`synth.bench.run`."""
