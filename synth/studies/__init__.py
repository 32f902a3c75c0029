"""Studies built on the pipeline: the simulated Gray-code ground-truth capture."""
