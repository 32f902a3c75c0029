"""Datasets on disk: the sample writer (atomic folders, manifest, splits, resume), sweeps that
re-develop stored passes, and the executors that run samples in parallel."""
