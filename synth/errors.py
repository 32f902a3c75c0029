"""Exceptions raised on purpose. The CLI (:func:`synth.cli.main`) prints each as one line,
``synth COMMAND: error: MESSAGE``, and exits with its :attr:`SynthError.exit_code`: 2 for a user
error (config, arguments, input files), 1 for a runtime error (a failed render, a write that the
storage refused)."""

from __future__ import annotations


class SynthError(Exception):
    """Base class of every error synth raises on purpose (exit code 1: a runtime failure)."""

    exit_code = 1


class ConfigError(SynthError, ValueError):
    """A config, a scene spec or a CLI argument is invalid. The message names the key path.
    Exit code 2."""

    exit_code = 2


class InputFileError(ConfigError):
    """A file synth was given, or found in a dataset it was given, cannot be used: missing, a
    folder, unreadable, not UTF-8 text, empty, truncated or malformed. The message starts with
    the file's path. Exit code 2 (bad input)."""


class OutputError(SynthError):
    """An output cannot be written: permission denied, a full disk, a path that runs through a
    file. The message names the output as the user gave it. Exit code 1 (a runtime error)."""


class GroundTruthError(SynthError):
    """A rendered sample failed its ground-truth check and must not be written. Deterministic:
    the same config and seed render the same sample and fail the same way, so the executors do
    not retry it."""

    #: rendering the same sample again gives the same failure (the executors do not retry it)
    deterministic = True
