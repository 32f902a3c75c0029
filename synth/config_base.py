"""Base class for every typed stage config.

Each stage (pattern, rig, render, sensor, ISP, PPN, export) owns a pydantic model derived from
:class:`StrictModel`. Unknown keys are errors (``extra="forbid"``); the top-level loader in
:mod:`synth.config` turns pydantic's errors into messages that name the key path and suggest the
closest valid key.
"""

from __future__ import annotations

import difflib
import types
import typing
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from synth.errors import ConfigError


class StrictModel(BaseModel):
    """Frozen, strict-keyed config model. Dump with ``model_dump(mode="json")``."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def _unwrap(tp: Any) -> Any:
    """``X | None`` -> X (for walking nested models)."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return tp


def model_at(root: type[BaseModel], loc: Sequence[str | int]) -> type[BaseModel] | None:
    """The pydantic model class at ``loc`` inside ``root`` (for close-match hints), or None."""
    cur: Any = root
    for part in loc:
        cur = _unwrap(cur)
        if isinstance(cur, type) and issubclass(cur, BaseModel):
            if not isinstance(part, str) or part not in cur.model_fields:
                return None
            cur = cur.model_fields[part].annotation
        else:
            origin, args = typing.get_origin(cur), typing.get_args(cur)
            if origin in (list, tuple) and args and isinstance(part, int):
                cur = args[0]
            elif origin is dict and args:
                cur = args[1]
            else:
                return None
    cur = _unwrap(cur)
    return cur if isinstance(cur, type) and issubclass(cur, BaseModel) else None


def field_paths(root: type[BaseModel], name: str, max_depth: int = 4) -> list[str]:
    """Dotted paths of every field called ``name`` in ``root``'s nested models (shallowest
    first), e.g. ``field_paths(GenerateConfig, "sensor") == ["camera.sensor"]``."""
    found: list[str] = []
    level: list[tuple[str, type[BaseModel]]] = [("", root)]
    for _ in range(max_depth):
        nxt: list[tuple[str, type[BaseModel]]] = []
        for prefix, model in level:
            for fname, f in model.model_fields.items():
                path = f"{prefix}{fname}"
                if fname == name:
                    found.append(path)
                sub = model_at(model, (fname,))
                if sub is not None:
                    nxt.append((path + ".", sub))
        level = nxt
    return found


def validation_error_to_config_error(
    exc: ValidationError, root: type[BaseModel], source: str = "", prefix: tuple[str, ...] = (),
    moved: dict[str, str] | None = None,
) -> ConfigError:
    """A pydantic error as a :class:`ConfigError` naming each key path (``render.projector_spp``),
    with the offending value and, for unknown keys, the closest valid key. ``prefix`` is the key
    path of ``root`` inside a larger file (e.g. ``("pattern",)``); ``moved`` maps key paths of an
    earlier schema to where they went (``camera.sensor.f_number`` -> ``camera.optics.f_number``)."""
    lines = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        path = ".".join(str(p) for p in (*prefix, *loc)) or "<root>"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden" and loc and moved and path in moved:
            msg = f"this key moved: use {moved[path]}"
        elif err["type"] == "extra_forbidden" and loc:
            parent = model_at(root, loc[:-1])
            if parent is not None:
                # the same name elsewhere (`sensor` -> `camera.sensor`) beats a look-alike here
                elsewhere = [".".join(filter(None, (*prefix, q))) for q in field_paths(root, str(loc[-1]))]
                close = difflib.get_close_matches(str(loc[-1]), list(parent.model_fields), n=1, cutoff=0.5)
                msg = "unknown key"
                if elsewhere:
                    msg += f"; did you mean {elsewhere[0]!r}?"
                else:
                    msg += f"; did you mean {close[0]!r}?" if close else f"; valid keys are {list(parent.model_fields)}"
        elif "input" in err and err["type"] != "missing" and not isinstance(err["input"], (dict, list)):
            msg += f" (got {err['input']!r})"
        lines.append(f"{path}: {msg}")
    prefix = f"{source}: " if source else ""
    return ConfigError(prefix + "; ".join(lines))
