"""Base class of every typed stage config, the field markers, and the registry-name type.

Each stage (pattern, rig, render, sensor, ISP, PPN, export) owns a pydantic model derived from
:class:`StrictModel`. Unknown keys are errors (``extra="forbid"``), non-finite numbers are errors
(``allow_inf_nan=False``: ``.inf``/``.nan`` in YAML never reach a stage); the top-level loader in
:mod:`synth.config` turns pydantic's errors into messages that name the key path and suggest the
closest valid key.

**Where an effect acts** is declared once, on its config field, with one of the markers
:data:`RENDER`, :data:`POST_RENDER`, :data:`DATASET` (or :func:`render_if`) in the field's
``Annotated`` metadata; a field without one inherits the marker of the nearest section above it.
The render fingerprint (what the stored passes depend on: :func:`render_fingerprint`), the sweep's
refusals and the list of sweepable keys (:func:`sweepable_paths`) are all derived from these
markers, so a new effect needs no edit anywhere else::

    class SensorConfig(StrictModel):
        row_noise_dn: Annotated[float, POST_RENDER] = Field(0.0, ...)

**Registry names** (``isp.demosaic: bilinear``) are validated by one annotated type,
:func:`RegistryName`, which imports the registry only when a value is validated (loading a
config never imports the stages' implementations before it is needed).
"""

from __future__ import annotations

import difflib
import enum
import importlib
import types
import typing
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, ValidationError

from synth.errors import ConfigError


class StrictModel(BaseModel):
    """Frozen, strict-keyed config model with finite numbers only. Dump with
    ``model_dump(mode="json")``."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


# --------------------------------------------------------------------------------------------
# Where an effect acts: field markers
# --------------------------------------------------------------------------------------------


class Acts(enum.Enum):
    """When a config value takes effect."""

    RENDER = "render"  #: the rendered passes depend on it: changing it needs ``synth generate``
    POST_RENDER = "post_render"  #: applied to the stored passes: ``synth sweep`` can vary it
    DATASET = "dataset"  #: shapes the dataset itself (what is stored, how): fixed for a dataset


@dataclass(frozen=True)
class ActsAt:
    """A field marker (``Annotated[T, RENDER]``). ``when``: the name of a boolean property of the
    model holding the field; the field then acts at render time only where that property is
    true (the thin lens's aperture is rendered only with ``defocus: render``), else after it.
    ``reason``: what a refused sweep says instead of the generic hint."""

    acts: Acts
    when: str | None = None
    reason: str | None = None


RENDER = ActsAt(Acts.RENDER)
POST_RENDER = ActsAt(Acts.POST_RENDER)
DATASET = ActsAt(Acts.DATASET)


def render_if(prop: str) -> ActsAt:
    """The marker of a field that acts at render time where the model's property ``prop`` is
    true, and after the render elsewhere."""
    return ActsAt(Acts.RENDER, when=prop)


def field_marker(model: type[BaseModel], name: str) -> ActsAt | None:
    """The marker of ``model.name`` (None: it inherits its section's)."""
    f = model.model_fields.get(name)
    if f is None:
        return None
    return next((m for m in f.metadata if isinstance(m, ActsAt)), None)


def marker_at(root: type[BaseModel], path: Sequence[str], default: ActsAt = RENDER) -> tuple[ActsAt, str] | None:
    """The effective marker of the key path ``path`` in ``root`` (the nearest one on the way down,
    else ``default``) and the path of the field that carries it; None when ``path`` is not a key
    of ``root`` (a part of a mapping-typed field, e.g. ``scene.object_families.blob``, belongs to
    that field)."""
    cur: type[BaseModel] | None = root
    found, where = default, ""
    for i, part in enumerate(path):
        if cur is None:
            return found, where  # inside a non-model field (a mapping or a list): the field's marker
        if part not in cur.model_fields:
            return None
        m = field_marker(cur, part)
        if m is not None:
            found, where = m, ".".join(path[: i + 1])
        cur = model_at(cur, (part,))
    return found, where


def _walk(model: BaseModel, prefix: tuple[str, ...], inherited: ActsAt) -> Iterator[tuple[tuple[str, ...], ActsAt, BaseModel, str]]:
    for name in type(model).model_fields:
        marker = field_marker(type(model), name) or inherited
        value = getattr(model, name)
        if isinstance(value, BaseModel):
            yield from _walk(value, (*prefix, name), marker)
        else:
            yield (*prefix, name), marker, model, name


def acts_at_render(marker: ActsAt, owner: BaseModel) -> bool:
    """Whether a field with ``marker`` of the model instance ``owner`` acts at render time."""
    if marker.acts is not Acts.RENDER:
        return False
    return True if marker.when is None else bool(getattr(owner, marker.when))


def render_fingerprint(cfg: BaseModel, default: ActsAt = RENDER) -> dict[str, Any]:
    """What the rendered passes of ``cfg`` depend on, as plain data: ``{"rig.baseline_m": 0.165,
    ...}`` for every leaf field that acts at render time (:func:`acts_at_render`). Two configs
    with equal fingerprints render the same passes; a sweep refuses a variant that changes it."""
    out: dict[str, Any] = {}
    for path, marker, owner, name in _walk(cfg, (), default):
        if acts_at_render(marker, owner):
            value = owner.model_dump(mode="json", include={name})[name]
            out[".".join(path)] = value
    return out


def leaf_paths(root: type[BaseModel], default: ActsAt = RENDER) -> Iterator[tuple[str, ActsAt]]:
    """Every leaf key path of ``root`` (the schema, not an instance) with its effective marker."""

    def walk(model: type[BaseModel], prefix: tuple[str, ...], inherited: ActsAt) -> Iterator[tuple[str, ActsAt]]:
        for name in model.model_fields:
            marker = field_marker(model, name) or inherited
            sub = model_at(model, (name,))
            if sub is not None:
                yield from walk(sub, (*prefix, name), marker)
            else:
                yield ".".join((*prefix, name)), marker

    yield from walk(root, (), default)


def sweepable_paths(root: type[BaseModel], default: ActsAt = RENDER) -> list[str]:
    """The key paths a sweep may vary: the leaves that act after the render, or only at render
    time under a condition (:func:`render_if`: a sweep checks the condition per variant)."""
    return [p for p, m in leaf_paths(root, default) if m.acts is Acts.POST_RENDER or m.when is not None]


# --------------------------------------------------------------------------------------------
# Registry names
# --------------------------------------------------------------------------------------------


def lookup_registry(ref: str):
    """The registry ``"module:ATTRIBUTE"``, imported now (a config names it by this string so that
    defining the config never imports the stage that implements it)."""
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


def RegistryName(ref: str) -> Any:  # noqa: N802 - a type factory, named like a type
    """``Annotated[str, ...]`` of a field whose value must be a name in the registry ``ref``
    (``"module:ATTRIBUTE"``, e.g. ``"synth.camera.isp:DEMOSAICERS"``). The registry is imported
    when a value is validated; an unknown name is a validation error that pydantic reports
    with its key path (``camera.isp.demosaic: unknown demosaicer 'x'; choose one of ...``).

    >>> from pydantic import BaseModel
    >>> class C(BaseModel):
    ...     scramble: RegistryName("synth.rig.pattern:SCRAMBLE_METHODS") = "permute_fringe"
    >>> C().scramble
    'permute_fringe'
    """

    def check(value: str) -> str:
        try:
            lookup_registry(ref).get_method(value)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return value

    return Annotated[str, AfterValidator(check)]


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
            for fname, _f in model.model_fields.items():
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
