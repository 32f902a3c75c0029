"""Text inputs (YAML, JSON, split lists) read with errors that name the file.

Every reader here raises :class:`~synth.errors.InputFileError` (exit code 2 in the CLI) for a
path that is missing or a folder, cannot be read, is not UTF-8 text, or does not parse; the
message starts with the path, e.g. ``out/ds/samples/000000/meta.json: not valid JSON (line 3
column 1: Expecting value)``.
"""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path
from typing import Any

from synth.errors import InputFileError
from synth.io.files import os_reason

__all__ = ["json_text", "os_reason", "read_bytes_file", "read_json_file", "read_json_mapping", "read_text_file",
           "plain_copy", "read_yaml_file", "require_key", "write_json", "yaml_load", "yaml_safe_dump", "yaml_safe_load"]


def read_bytes_file(path: str | os.PathLike[str], what: str = "file") -> bytes:
    """The bytes of ``path``; a missing path, a folder or a read error is an :class:`InputFileError`."""
    p = Path(path)
    if p.is_dir():
        raise InputFileError(f"{p}: is a folder, expected a {what}")
    try:
        return p.read_bytes()
    except FileNotFoundError:
        raise InputFileError(f"{p}: no such {what}") from None
    except OSError as exc:
        raise InputFileError(f"{p}: cannot read: {os_reason(exc)}") from None


def read_text_file(path: str | os.PathLike[str], what: str = "file") -> str:
    """``path`` decoded as UTF-8 (a leading BOM is dropped); bytes that are not UTF-8 name the
    offset of the first bad byte."""
    data = read_bytes_file(path, what)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{Path(path)}: not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r}); "
                             f"expected a {what}") from None


def read_json_file(path: str | os.PathLike[str], what: str = "JSON file") -> Any:
    """The JSON value in ``path`` (empty, truncated or malformed files are refused)."""
    text = read_text_file(path, what)
    if not text.strip():
        raise InputFileError(f"{Path(path)}: empty file, expected a {what}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{Path(path)}: not valid JSON (line {exc.lineno} column {exc.colno}: {exc.msg}); "
                             f"the file is truncated or corrupt") from None


def read_json_mapping(path: str | os.PathLike[str], what: str = "JSON file") -> dict[str, Any]:
    """:func:`read_json_file` of a file whose top level must be an object."""
    data = read_json_file(path, what)
    if not isinstance(data, dict):
        raise InputFileError(f"{Path(path)}: expected a JSON object at the top level, got {type(data).__name__}")
    return data


def _safe_yaml() -> tuple[type, type]:
    """(safe loader, safe dumper): libyaml's C parser and emitter where PyYAML was built with it
    (the wheels are), the pure-Python ones otherwise: the same documents and text, about 10x
    faster (a study reads thousands of scene and config files)."""
    import yaml

    if getattr(yaml, "__with_libyaml__", False):
        return yaml.CSafeLoader, yaml.CSafeDumper
    return yaml.SafeLoader, yaml.SafeDumper


def _safe_loader() -> type:
    return _safe_yaml()[0]


def yaml_safe_load(text: str) -> Any:
    """``yaml.safe_load`` through :func:`_safe_loader` (duplicate keys as PyYAML takes them: the
    last wins; :func:`yaml_load` refuses them)."""
    loader = _safe_loader()(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def yaml_safe_dump(data: Any, **kwargs: Any) -> str:
    """``yaml.safe_dump(data, **kwargs)`` through libyaml's emitter where PyYAML has it (the same
    text, a few times faster)."""
    import yaml

    return yaml.dump(data, Dumper=_safe_yaml()[1], **kwargs)


def plain_copy(data: Any) -> Any:
    """A deep copy of plain YAML data (mappings, lists, scalars; tuples become lists), as a
    ``safe_dump`` then ``safe_load`` round trip gives it, through libyaml where available."""
    return yaml_safe_load(yaml_safe_dump(data))


@functools.lru_cache(maxsize=1)
def _unique_key_loader():
    """:func:`_safe_loader` that refuses a mapping holding a key twice (YAML says keys are unique;
    PyYAML silently keeps the last one)."""
    import yaml

    class UniqueKeyLoader(_safe_loader()):
        def construct_mapping(self, node, deep=False):  # noqa: ANN001, ANN202
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node.start_mark.line + 1)
                except TypeError:  # an unhashable key: the base class reports it
                    continue
                if first != key_node.start_mark.line + 1:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (line {first} and line {key_node.start_mark.line + 1})",
                        None)
            return super().construct_mapping(node, deep=deep)

    return UniqueKeyLoader


def yaml_load(text: str) -> Any:
    """``yaml.safe_load`` that refuses duplicate keys (:class:`yaml.YAMLError` naming both lines)."""
    loader = _unique_key_loader()(text)  # a safe loader's subclass: no Python tags
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_yaml_file(path: str | os.PathLike[str], what: str = "YAML file") -> Any:
    """The YAML value in ``path``, read with a safe loader only (``None`` for an empty document;
    the callers decide whether that is allowed). A key given twice in one mapping is an error
    naming both lines."""
    import yaml

    text = read_text_file(path, what)
    try:
        return yaml_load(text)
    except yaml.YAMLError as exc:
        detail = " ".join(str(exc).split())
        raise InputFileError(f"{Path(path)}: not valid YAML: {detail}") from None


def require_key(data: Any, path: str | os.PathLike[str], *keys: str) -> Any:
    """``data[k0][k1]...`` of a file's parsed content; a missing key or a non-mapping on the way
    is an :class:`InputFileError` naming the file and the key path."""
    cur = data
    for i, k in enumerate(keys):
        if not isinstance(cur, dict) or k not in cur:
            raise InputFileError(f"{Path(path)}: no key {'.'.join(keys[: i + 1])!r}; the file is incomplete or not "
                                 f"written by synth")
        cur = cur[k]
    return cur


def _plain(o: Any) -> Any:
    """``o`` as plain JSON data: numpy arrays and scalars, paths, tuples and sets become lists,
    numbers and strings; a float that is not finite (NaN, +-inf) becomes ``None`` (JSON null)."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if o is None or isinstance(o, (str, bool, int)):
        return o
    if isinstance(o, dict):
        return {str(k) if not isinstance(k, str) else k: _plain(v) for k, v in o.items()}
    if isinstance(o, (list, tuple, set, frozenset)):
        return [_plain(v) for v in (sorted(o) if isinstance(o, (set, frozenset)) else o)]
    if isinstance(o, Path):
        return str(o)
    import numpy as np

    if isinstance(o, np.ndarray):
        return _plain(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return _plain(o.item())
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def json_text(data: Any, indent: int | None = 2) -> str:
    """Standard JSON text of ``data`` (what every JSON file synth writes holds): numpy values
    and paths as plain JSON, and a value that is not finite as ``null``, never the bare ``NaN``
    or ``Infinity`` that strict JSON readers refuse.

    >>> json_text({"epe": float("inf"), "n": 3}, indent=None)
    '{"epe": null, "n": 3}'
    """
    return json.dumps(_plain(data), indent=indent, allow_nan=False) + ("\n" if indent is not None else "")


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write :func:`json_text` of ``data`` atomically (a temporary name in the same folder, then
    a rename); an error of the storage names the file. The reader is :func:`read_json_file`."""
    path = Path(path)
    text = json_text(data)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(text.encode("utf-8"))
        os.replace(tmp, path)
    except OSError as exc:  # named by the file the user knows, not by its temporary name
        tmp.unlink(missing_ok=True)
        raise type(exc)(exc.errno, exc.strerror or str(exc), os.fspath(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
