"""Looking at a dataset: one contact sheet per sample and a static HTML gallery.

A contact sheet (``NNNNNN.png``) holds six tiles of the left view's data, labelled:

====================  ==========================================================================
left / right image    ``im0.png`` / ``im1.png`` as stored (sensor + ISP)
PPN phase             the wrapped phase of ``ppn0.exr`` in OpenCV's cyclic ``TWILIGHT`` map
                      (-π and +π meet in the same colour), grey where PPN masked the pixel
                      (modulation below ``threshold_modulation`` of the sample's meta)
disparity             ``disp0.pfm`` in ``TURBO`` over the sample's own range, black = no GT,
                      with a scale bar labelled in pixels
masks                 ``mask0nocc.png`` (seen by both cameras) and ``mask0lit.png`` (lit by
                      the projector), white = set
====================  ==========================================================================

A header line gives the sample's disparity range, its GT check (the largest reprojection error
against its tolerance), the exposure of each camera and the ambient/projector ratio (the
scene's, times the ``camera.sensor.ambient_level`` / ``projector_gain`` a sweep variant sets).

For a dataset (or a sweep variant, which is one) :func:`write_dataset_preview` writes every
sheet plus ``index.html``: a table with a thumbnail per sample, linked to its sheet, and the
same figures, with relative links only (the folder can be copied or opened from disk, no
network). For a sweep folder (``sweep.json``) it writes one gallery per variant and an index of
the variants with their parameters.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from synth.errors import ConfigError, InputFileError
from synth.io.text import write_json

#: Tile width of a sheet: views are scaled to this width (nearest for enlarging tiny renders).
TILE_WIDTH_PX = 360
#: Width of the gallery's thumbnails (``thumbs/NNNNNN.png``).
THUMB_WIDTH_PX = 360
LABEL_HEIGHT_PX = 22
LEGEND_HEIGHT_PX = 34
HEADER_HEIGHT_PX = 44
MARGIN_PX = 6
#: Marker file of a preview folder (a later preview may replace a folder holding it).
PREVIEW_JSON = "preview.json"
FONT = cv2.FONT_HERSHEY_SIMPLEX


def _json(path: Path, what: str) -> dict[str, Any]:
    from synth.io.text import read_json_mapping

    return read_json_mapping(path, what)


def _get(data: Any, *keys: str | int, default: Any = None) -> Any:
    cur = data
    for k in keys:
        try:
            cur = cur[k]
        except (KeyError, IndexError, TypeError):
            return default
    return cur


def _number(x: Any) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


# --------------------------------------------------------------------------------------------
# What a sample says about itself
# --------------------------------------------------------------------------------------------


def sample_summary(folder: str | Path, split: str | None = None) -> dict[str, Any]:
    """Figures of one sample folder, from its ``meta.json`` and ``scene.yaml``.

    Returns plain data: ``name``, ``split``, ``disparity_range_px`` [lo, hi], ``gt_check``
    (``max_error_px``, ``tolerance_px``, ``passed``), ``exposure_s`` [left, right],
    ``ambient_ratio_scene`` (the scene's ambient/projector ratio at its reference depth),
    ``ambient_level``, ``projector_gain``, ``ambient_ratio`` (scene x level / gain) and
    ``sweep`` (a variant's swept parameters, else None).
    """
    from synth.scene.spec import load_scene

    folder = Path(folder)
    meta = _json(folder / "meta.json", "sample meta.json")
    check = _get(meta, "ground_truth", "check", default={}) or {}
    rng = _get(meta, "ground_truth", "disparity_range_px")
    sensor_cfg = _get(meta, "config", "camera", "sensor", default={}) or {}
    level = _number(sensor_cfg.get("ambient_level"))
    gain = _number(sensor_cfg.get("projector_gain"))
    ratio_scene = None
    if (folder / "scene.yaml").exists():
        ratio_scene = _number(load_scene(folder / "scene.yaml").ambient.ratio_to_projector)
    ratio = None
    if ratio_scene is not None:
        ratio = ratio_scene * (level if level is not None else 1.0) / (gain if gain else 1.0)
    return {
        "name": folder.name,
        "split": split,
        "disparity_range_px": [_number(v) for v in rng] if isinstance(rng, list) and len(rng) == 2 else None,
        "gt_check": {"max_error_px": _number(check.get("max_reprojection_error_px")),
                     "tolerance_px": _number(check.get("tolerance_px")), "passed": check.get("passed")},
        "exposure_s": [_number(_get(meta, "cameras", i, "sensor", "exposure_s_used")) for i in (0, 1)],
        "ambient_ratio_scene": ratio_scene,
        "ambient_level": level,
        "projector_gain": gain,
        "ambient_ratio": ratio,
        "ppn_threshold_modulation": _number(_get(meta, "cameras", 0, "ppn", "threshold_modulation")),
        "sweep": _get(meta, "sweep", "parameters"),
    }


def _fmt(x: float | None, spec: str, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:{spec}}{unit}"


def describe(summary: dict[str, Any]) -> list[str]:
    """The figures of :func:`sample_summary` as short text lines (sheet header, HTML cells)."""
    lo, hi = summary["disparity_range_px"] or (None, None)
    chk = summary["gt_check"]
    verdict = {True: "passed", False: "FAILED"}.get(chk["passed"], "unknown")
    exp = [_fmt(None if e is None else e * 1000.0, ".3g", " ms") for e in summary["exposure_s"]]
    ratio = _fmt(summary["ambient_ratio"], ".3g")
    if summary["ambient_level"] not in (None, 1.0) or summary["projector_gain"] not in (None, 1.0):
        ratio += (f" (scene {_fmt(summary['ambient_ratio_scene'], '.3g')} x ambient_level "
                  f"{_fmt(summary['ambient_level'], 'g')} / projector_gain {_fmt(summary['projector_gain'], 'g')})")
    return [
        f"disparity {_fmt(lo, '.0f')}-{_fmt(hi, '.0f')} px",
        f"GT check {verdict}: {_fmt(chk['max_error_px'], '.2e', ' px')} (tolerance {_fmt(chk['tolerance_px'], 'g', ' px')})",
        f"exposure L {exp[0]}, R {exp[1]}",
        f"ambient/projector {ratio}",
    ]


# --------------------------------------------------------------------------------------------
# The contact sheet
# --------------------------------------------------------------------------------------------


def _tile_size(h: int, w: int) -> tuple[int, int]:
    s = TILE_WIDTH_PX / w
    return max(1, round(h * s)), TILE_WIDTH_PX


def _fit(rgb: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    h, w = size_hw
    interp = cv2.INTER_NEAREST if rgb.shape[1] < w else cv2.INTER_AREA
    return cv2.resize(np.ascontiguousarray(rgb), (w, h), interpolation=interp)


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.45, colour=(20, 20, 20)) -> None:
    cv2.putText(img, text, org, FONT, scale, colour, 1, cv2.LINE_AA)


def _as_rgb(a: np.ndarray) -> np.ndarray:
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    a = a[..., :3]
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    return np.ascontiguousarray(a.astype(np.uint8))


def phase_to_rgb(phase_rad: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Wrapped phase (rad) -> uint8 RGB in the cyclic TWILIGHT map; invalid pixels mid-grey."""
    t = np.mod(np.nan_to_num(phase_rad.astype(np.float64), nan=0.0) + math.pi, 2.0 * math.pi) / (2.0 * math.pi)
    rgb = cv2.applyColorMap(np.clip(np.rint(t * 255.0), 0, 255).astype(np.uint8), cv2.COLORMAP_TWILIGHT)[..., ::-1]
    rgb = np.ascontiguousarray(rgb)
    bad = ~np.isfinite(phase_rad) if valid is None else (~valid | ~np.isfinite(phase_rad))
    rgb[bad] = 128
    return rgb


def disparity_to_rgb(disp_px: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Disparity -> uint8 RGB in TURBO over [lo, hi]; no GT (non-finite) black."""
    d = disp_px.astype(np.float64)
    ok = np.isfinite(d)
    span = hi - lo if hi > lo else 1.0
    t = np.zeros(d.shape, np.uint8)
    t[ok] = np.clip(np.rint((d[ok] - lo) / span * 255.0), 0, 255).astype(np.uint8)
    rgb = np.ascontiguousarray(cv2.applyColorMap(t, cv2.COLORMAP_TURBO)[..., ::-1])
    rgb[~ok] = 0
    return rgb


def colour_bar(width: int, colormap: int, labels: Sequence[tuple[float, str]]) -> np.ndarray:
    """A horizontal colour bar (``labels``: (position 0..1, text)) of LEGEND_HEIGHT_PX, uint8 RGB."""
    img = np.full((LEGEND_HEIGHT_PX, width, 3), 255, np.uint8)
    x0, x1 = 8, width - 8
    ramp = np.linspace(0, 255, x1 - x0).astype(np.uint8)[None, :]
    bar = cv2.applyColorMap(np.repeat(ramp, 10, axis=0), colormap)[..., ::-1]
    img[2:12, x0:x1] = bar
    for pos, text in labels:
        x = int(round(x0 + pos * (x1 - x0 - 1)))
        cv2.line(img, (x, 12), (x, 16), (20, 20, 20), 1)
        (tw, _), _ = cv2.getTextSize(text, FONT, 0.4, 1)
        _text(img, text, (int(min(max(x - tw // 2, 0), width - tw)), 29), 0.4)
    return img


def nice_ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    """Round tick values (1, 2, 5 x 10^k steps) within [lo, hi], about ``n`` of them."""
    if not hi > lo:
        return [lo]
    raw = (hi - lo) / max(1, n - 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 5, 10) if m * mag >= raw), default=raw)
    first = math.ceil(lo / step) * step
    ticks = [first + k * step for k in range(int((hi - first) / step) + 1)]
    return [t for t in ticks if lo <= t <= hi] or [lo, hi]


def contact_sheet(folder: str | Path, summary: dict[str, Any] | None = None) -> np.ndarray:
    """The sheet of one sample folder, uint8 RGB (see the module docstring)."""
    from synth.io import read_exr, read_pfm, read_png

    folder = Path(folder)
    summary = summary or sample_summary(folder)
    disp = read_pfm(folder / "disp0.pfm")
    if disp.ndim != 2:
        raise InputFileError(f"{folder / 'disp0.pfm'}: expected one channel, got shape {list(disp.shape)}")
    h, w = disp.shape
    size = _tile_size(h, w)
    tiles: list[tuple[str, np.ndarray, np.ndarray | None]] = []

    def view(name: str, label: str) -> None:
        p = folder / name
        if not p.exists():
            tiles.append((f"{label}: no {name}", np.full((h, w, 3), 200, np.uint8), None))
            return
        im = _as_rgb(read_png(p))
        if im.shape[:2] != (h, w):
            raise InputFileError(f"{p}: {im.shape[1]}x{im.shape[0]} px, disp0.pfm is {w}x{h} px")
        tiles.append((label, im, None))

    view("im0.png", "left image")
    view("im1.png", "right image")
    if (folder / "ppn0.exr").exists():
        ch = read_exr(folder / "ppn0.exr")
        if "phase" not in ch or ch["phase"].shape != (h, w):
            raise InputFileError(f"{folder / 'ppn0.exr'}: no {h}x{w} 'phase' channel (has {sorted(ch)})")
        thr = summary.get("ppn_threshold_modulation")
        valid = None if thr is None or "modulation" not in ch else ch["modulation"] >= thr
        ticks = [(0.0, "-pi"), (0.25, "-pi/2"), (0.5, "0"), (0.75, "pi/2"), (1.0, "pi")]
        tiles.append(("PPN phase (cyclic; grey = masked)", phase_to_rgb(ch["phase"], valid),
                      colour_bar(size[1], cv2.COLORMAP_TWILIGHT, ticks)))
    else:
        tiles.append(("PPN phase: no ppn0.exr", np.full((h, w, 3), 200, np.uint8), None))
    finite = disp[np.isfinite(disp)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    labels = [((t - lo) / (hi - lo) if hi > lo else 0.5, f"{t:g} px") for t in nice_ticks(lo, hi)]
    tiles.append(("disparity (black = no GT)", disparity_to_rgb(disp, lo, hi), colour_bar(size[1], cv2.COLORMAP_TURBO, labels)))
    view("mask0nocc.png", "mask nocc (seen by both)")
    view("mask0lit.png", "mask lit (projector)")

    cols, rows = 3, 2
    cell_h = LABEL_HEIGHT_PX + size[0] + LEGEND_HEIGHT_PX
    sheet_w = cols * size[1] + (cols + 1) * MARGIN_PX
    sheet = np.full((HEADER_HEIGHT_PX + rows * cell_h + (rows + 1) * MARGIN_PX, sheet_w, 3), 255, np.uint8)
    lines = describe(summary)
    sweep = summary.get("sweep")
    title = f"sample {summary['name']}" + (f" ({summary['split']})" if summary.get("split") else "")
    if sweep:
        title += "  variant " + ", ".join(f"{k}={v}" for k, v in sweep.items())
    _text(sheet, title[:140], (MARGIN_PX, 17), 0.5)
    _text(sheet, "; ".join(lines)[:160], (MARGIN_PX, 37), 0.42)
    for k, (label, img, legend) in enumerate(tiles):
        r, c = divmod(k, cols)
        x = MARGIN_PX + c * (size[1] + MARGIN_PX)
        y = HEADER_HEIGHT_PX + MARGIN_PX + r * (cell_h + MARGIN_PX)
        _text(sheet, label[:52], (x, y + 15))
        sheet[y + LABEL_HEIGHT_PX:y + LABEL_HEIGHT_PX + size[0], x:x + size[1]] = _fit(img, size)
        if legend is not None:
            sheet[y + LABEL_HEIGHT_PX + size[0]:y + cell_h, x:x + size[1]] = legend
    return sheet


# --------------------------------------------------------------------------------------------
# Folders: a sample, a dataset, a sweep
# --------------------------------------------------------------------------------------------


def kind_of(path: str | Path) -> str:
    """``"sample"``, ``"dataset"`` or ``"sweep"``; anything else is a :class:`ConfigError`."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{p}: no such folder")
    if not p.is_dir():
        raise ConfigError(f"{p}: is a file, expected a dataset, a sweep or a sample folder")
    if (p / "meta.json").exists() and (p / "disp0.pfm").exists():
        return "sample"
    if (p / "dataset.json").exists() or (p / "samples").is_dir():
        return "dataset"
    if (p / "sweep.json").exists():
        return "sweep"
    raise ConfigError(f"{p}: neither a dataset (dataset.json, samples/), a sweep (sweep.json) nor a sample folder "
                      f"(meta.json, disp0.pfm)")


def _splits(root: Path) -> dict[str, str]:
    """Sample folder name -> split, from ``splits/{train,val,test}.txt`` (``left right disp``)."""
    from synth.dataset.writer import SPLITS
    from synth.io.text import read_text_file

    out: dict[str, str] = {}
    for s in SPLITS:
        f = root / "splits" / f"{s}.txt"
        if f.exists():
            for line in read_text_file(f, "split list").splitlines():
                if line.split():
                    out[Path(line.split()[0]).parent.name] = s
    return out


def write_sample_sheet(folder: Path, out_path: Path, split: str | None = None,
                       thumb_path: Path | None = None) -> dict[str, Any]:
    """Write one sheet (PNG), and a thumbnail THUMB_WIDTH_PX wide if asked; returns the summary."""
    from synth.io import write_png_u8

    summary = sample_summary(folder, split)
    sheet = contact_sheet(folder, summary)
    write_png_u8(out_path, sheet)
    if thumb_path is not None:
        h = max(1, round(sheet.shape[0] * THUMB_WIDTH_PX / sheet.shape[1]))
        write_png_u8(thumb_path, cv2.resize(sheet, (THUMB_WIDTH_PX, h), interpolation=cv2.INTER_AREA))
    return summary


_CSS = ("body{font-family:sans-serif;margin:16px;color:#222}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:4px 8px;vertical-align:top;text-align:left;font-size:13px}"
        "img{border:1px solid #999}.bad{color:#b00;font-weight:bold}")


def _page(title: str, body: str) -> str:
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{_CSS}</style></head><body>\n<h1>{html.escape(title)}</h1>\n{body}\n</body></html>\n")


def dataset_index_html(title: str, rows: list[dict[str, Any]], note: str = "") -> str:
    """The gallery page: one row per sample (thumbnail linked to its sheet, and its figures)."""
    cells = []
    for s in rows:
        lines = describe(s)
        passed = s["gt_check"]["passed"]
        check = f"<span class=\"bad\">{html.escape(lines[1])}</span>" if passed is not True else html.escape(lines[1])
        img, thumb = html.escape(s["sheet"]), html.escape(s.get("thumb", s["sheet"]))
        cells.append(
            f"<tr><td><a href=\"{img}\"><img src=\"{thumb}\" width=\"{THUMB_WIDTH_PX}\" "
            f"alt=\"sample {html.escape(s['name'])}\"></a></td>"
            f"<td><b>{html.escape(s['name'])}</b><br>split {html.escape(str(s.get('split') or 'n/a'))}</td>"
            f"<td>{html.escape(lines[0])}</td><td>{check}</td><td>{html.escape(lines[2])}</td>"
            f"<td>{html.escape(lines[3])}</td></tr>")
    head = ("<tr><th>contact sheet</th><th>sample</th><th>disparity range</th><th>GT check</th>"
            "<th>exposure</th><th>ambient ratio</th></tr>")
    return _page(title, (f"<p>{html.escape(note)}</p>\n" if note else "") +
                 f"<table>\n{head}\n" + "\n".join(cells) + "\n</table>")


def preview_dataset_into(root: Path, out: Path) -> dict[str, Any]:
    """Sheets of every complete sample of ``root`` and ``index.html`` into the (new) folder ``out``.
    A manifest that lists samples which are missing is refused (the gallery would look whole)."""
    from synth.dataset.verify import require_listed_samples
    from synth.dataset.writer import existing_samples

    samples = existing_samples(root)
    if not samples:
        raise ConfigError(f"{root}: no complete samples (samples/NNNNNN with meta.json) to preview")
    require_listed_samples(root, "preview")
    splits = _splits(root)
    rows = []
    (out / "thumbs").mkdir()
    for _, folder in sorted(samples.items()):
        summary = write_sample_sheet(folder, out / f"{folder.name}.png", splits.get(folder.name),
                                     out / "thumbs" / f"{folder.name}.png")
        rows.append({**summary, "sheet": f"{folder.name}.png", "thumb": f"thumbs/{folder.name}.png"})
    note = ""
    ds = root / "dataset.json"
    if ds.exists():
        sweep = _get(_json(ds, "synth dataset.json"), "sweep")
        if isinstance(sweep, dict):
            note = "sweep variant " + ", ".join(f"{k}={v}" for k, v in (sweep.get("parameters") or {}).items())
    (out / "index.html").write_text(dataset_index_html(f"synth dataset {root.resolve().name}", rows, note), encoding="utf-8")
    record = {"kind": "dataset", "source": str(root.resolve()), "samples": rows}
    write_json(out / PREVIEW_JSON, record)
    return record


def sweep_completeness(root: Path, sweep: dict[str, Any]) -> str | None:
    """None for a finished sweep, else what is missing: ``"incomplete sweep: 3 of 4 variants,
    10 of 12 variant samples; finish it with `synth sweep --resume`"``."""
    from synth.dataset.writer import existing_samples

    variants = sweep.get("variants") if isinstance(sweep.get("variants"), list) else []
    samples = sweep.get("samples") if isinstance(sweep.get("samples"), list) else []
    want = len(variants) * len(samples)
    names = [str(_get(v, "name", default="")) for v in variants]
    have_v = [n for n in names if n and (root / n / "dataset.json").is_file()]
    have = sum(len(existing_samples(root / n)) for n in have_v)
    if have >= want and len(have_v) == len(names):
        return None
    return (f"incomplete sweep: {len(have_v)} of {len(names)} variants, {have} of {want} variant samples present; "
            f"finish it with `synth sweep --resume` (same arguments)")


def preview_sweep_into(root: Path, out: Path) -> dict[str, Any]:
    """One gallery per variant (``out/<variant>/index.html``) and an index of the variants; an
    interrupted sweep is previewed with what it holds and says so (``record["incomplete"]``, the
    index page's first line)."""
    sweep = _json(root / "sweep.json", "sweep.json")
    variants = sweep.get("variants") if isinstance(sweep.get("variants"), list) else []
    incomplete = sweep_completeness(root, sweep)
    rows = []
    for v in variants:
        name = str(_get(v, "name", default=""))
        if not name or not (root / name).is_dir():
            continue
        (out / name).mkdir()
        rec = preview_dataset_into(root / name, out / name)
        rows.append((name, _get(v, "parameters", default={}) or {}, len(rec["samples"])))
    if not rows:
        raise ConfigError(f"{root}: the sweep has no variant folders to preview"
                          + (f" ({incomplete})" if incomplete else ""))
    note = f"<p class=\"bad\">{html.escape(incomplete)}</p>\n" if incomplete else ""
    body = note + "<table>\n<tr><th>variant</th><th>parameters</th><th>samples</th></tr>\n" + "\n".join(
        f"<tr><td><a href=\"{html.escape(n)}/index.html\">{html.escape(n)}</a></td>"
        f"<td>{html.escape(', '.join(f'{k}={v}' for k, v in p.items()))}</td><td>{k}</td></tr>" for n, p, k in rows
    ) + "\n</table>"
    (out / "index.html").write_text(_page(f"synth sweep {root.resolve().name}", body), encoding="utf-8")
    record = {"kind": "sweep", "source": str(root.resolve()), "variants": [n for n, _, _ in rows],
              "incomplete": incomplete}
    write_json(out / PREVIEW_JSON, record)
    return record


def default_output(path: Path, kind: str) -> Path:
    """Where ``synth preview`` writes without ``--out``: ``DATASET/preview`` (a sample of a
    dataset: its dataset's preview folder; a standalone sample: ``<sample>-preview`` beside it)."""
    if kind == "sample":
        ds = path.parent.parent
        if path.parent.name == "samples" and (ds / "dataset.json").exists():
            return ds / PREVIEW_DIR
        return path.with_name(f"{path.name}-preview")
    return path / PREVIEW_DIR


#: Where ``synth preview`` may write inside a dataset or a sweep (the dataset format's place for it).
PREVIEW_DIR = "preview"


def write_preview(path: str | Path, out: str | Path | None = None) -> tuple[str, Path, int, str | None]:
    """``synth preview``: returns (kind, output folder, number of sheets written, a note: what an
    interrupted sweep lacks, else None).

    The output appears whole: it is written into a temporary folder and renamed. An earlier
    preview (its marker) is replaced; a sample's sheet is added to an earlier preview folder (or
    a new one). The output may not be the input, contain it, or lie inside a dataset anywhere
    but in its ``preview`` folder.
    """
    from synth.io.atomic import atomic_output_dir
    from synth.io.outputs import check_output_place, is_output_of

    path = Path(path)
    kind = kind_of(path)
    out = Path(out) if out is not None else default_output(path, kind)
    inputs = [("DATASET|SAMPLE", path)] if kind != "sample" else [("SAMPLE", path)]
    check_output_place(out, inputs, allowed_in_dataset=(PREVIEW_DIR,))
    if kind == "sample":
        with atomic_output_dir(out, "--out", command="preview", merge=is_output_of(out, "preview")) as tmp:
            write_sample_sheet(path, tmp / f"{path.name}.png")
        return kind, out, 1, None
    with atomic_output_dir(out, "--out", command="preview") as tmp:  # replaces only an earlier preview
        rec = preview_dataset_into(path, tmp) if kind == "dataset" else preview_sweep_into(path, tmp)
    n = len(rec["samples"]) if kind == "dataset" else sum(1 for _ in out.glob("*/[0-9]*.png"))
    return kind, out, n, rec.get("incomplete")
