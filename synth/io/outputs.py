"""Where a command may write: the rules that keep synth from deleting or overwriting what it
did not create.

* An output that equals, contains or lies inside one of the command's inputs is refused
  (:func:`check_output_place`): ``export D --out D``, ``pointcloud S --out S/disp0.pfm``.
* An output inside a dataset (a folder holding ``dataset.json``) or a sweep (``sweep.json``)
  is refused unless it is one of the places the dataset format gives that command
  (``DATASET/preview`` for ``synth preview``).
* A folder that is not empty is replaced only when it is an earlier output of the same command,
  recognised by the marker file that command wrote into it (:data:`OUTPUT_MARKER`,
  :func:`is_output_of`); a file is replaced only when the caller recognises it as its own
  (:func:`check_file_output`).
* Devices, pipes and sockets are never outputs (:func:`refuse_special`): ``--json /dev/null``
  must not replace the device node with a file.
"""

from __future__ import annotations

import json
import os
import stat
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from synth.errors import ConfigError

__all__ = ["DATASET_MARKERS", "OUTPUT_MARKER", "check_file_output", "check_output_place", "dataset_root_of",
           "is_output_of", "refuse_special", "write_marker"]

#: The marker file a command writes into its output folder: ``{"command": ..., "synth_version": ...}``.
OUTPUT_MARKER = ".synth-output.json"
#: Files that make a folder a dataset (``synth generate``, a sweep variant) or a sweep (``synth sweep``).
DATASET_MARKERS = ("dataset.json", "sweep.json")
#: Record files that earlier versions wrote instead of the marker, per command.
LEGACY_MARKERS = {"preview": "preview.json", "export": "export.json"}


def write_marker(folder: Path, command: str) -> None:
    """Mark ``folder`` as an output of ``synth <command>``."""
    import synth
    from synth.io.text import write_json

    write_json(folder / OUTPUT_MARKER, {"command": command, "synth_version": synth.__version__})


def is_output_of(folder: Path, command: str) -> bool:
    """Whether ``folder`` holds the marker of an earlier ``synth <command>`` (or, for commands
    that wrote one before the marker existed, their record file)."""
    marker = folder / OUTPUT_MARKER
    if marker.is_file():
        try:
            return json.loads(marker.read_text(encoding="utf-8")).get("command") == command
        except (OSError, ValueError, AttributeError):
            return False
    legacy = LEGACY_MARKERS.get(command)
    return legacy is not None and (folder / legacy).is_file()


def refuse_special(path: Path, what: str) -> None:
    """Refuse an output path that exists as a device, a pipe or a socket."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise ConfigError(f"{what} {path}: is a device, pipe or socket, not a file or folder; choose a file name")


def _resolved(p: Path) -> Path:
    return Path(os.path.abspath(os.path.realpath(p)))


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def dataset_root_of(path: Path) -> Path | None:
    """The nearest folder at or above ``path`` (resolved) that is a dataset or a sweep, or None."""
    p = _resolved(path)
    for d in (p, *p.parents):
        if any((d / m).is_file() for m in DATASET_MARKERS):
            return d
    return None


def check_output_place(out: str | os.PathLike[str], inputs: Iterable[tuple[str, str | os.PathLike[str] | None]],
                       what: str = "--out", *, allowed_in_dataset: Sequence[str] = (),
                       own_dataset: Callable[[Path], bool] | None = None) -> None:
    """Refuse an output that equals, contains or lies inside one of ``inputs``, or lies inside
    a dataset or a sweep.

    Parameters
    ----------
    out
        The output (folder or file) as the user gave it.
    inputs
        ``(how the user named it, path)`` of every input (``None`` paths are skipped).
    allowed_in_dataset
        Paths relative to a dataset root where this command may write (``("preview",)``).
    own_dataset
        ``own_dataset(root)`` is True for a dataset this command itself writes (``synth generate
        --resume`` into its dataset, ``synth sweep --resume`` into its sweep).

    Raises
    ------
    ConfigError
        Naming the output and the input or dataset it collides with.
    """
    o = _resolved(Path(out))
    root = dataset_root_of(o)
    rel = None if root is None else (o.relative_to(root) if o != root else Path("."))
    allowed_place = rel is not None and any(rel == Path(a) or Path(a) in rel.parents for a in allowed_in_dataset)
    for name, path in inputs:
        if path is None:
            continue
        i = _resolved(Path(path))
        if allowed_place and i == root:
            continue  # the dataset's own place for this command's output (DATASET/preview)
        label = f"{name} {path}" if name else str(path)
        if o == i:
            raise ConfigError(f"{what} {out}: is the input {label}; choose another output "
                              f"(synth never overwrites its inputs)")
        if _inside(i, o):
            raise ConfigError(f"{what} {out}: contains the input {label}; choose an output outside it")
        if _inside(o, i):
            raise ConfigError(f"{what} {out}: lies inside the input {label}; choose an output outside it")
    if root is None or allowed_place:
        return
    if root == o and own_dataset is not None and own_dataset(root):
        root = dataset_root_of(root.parent)  # its own dataset, unless that lies inside another one
        if root is None:
            return
    kind = "sweep" if (root / "sweep.json").is_file() and not (root / "dataset.json").is_file() else "dataset"
    allowed = "".join(f"; inside it, this command writes only to {root / a}" for a in allowed_in_dataset)
    where = "is the" if o == root else "lies inside the"
    raise ConfigError(f"{what} {out}: {where} {kind} {root}, which has no place for it{allowed}; "
                      f"choose an output outside the {kind}")


def check_file_output(path: Path, what: str, ours: Callable[[Path], bool], command: str) -> None:
    """Refuse to replace an existing file that ``ours(path)`` does not recognise as an earlier
    output of ``command`` (a device, pipe or socket is always refused)."""
    refuse_special(path, what)
    if path.is_symlink() or (path.exists() and not path.is_file()):
        raise ConfigError(f"{what} {path}: exists and is not a regular file; choose another name")
    if path.exists() and not ours(path):
        raise ConfigError(f"{what} {path}: exists and was not written by synth {command}; choose another name "
                          f"(synth never overwrites what it did not write)")
