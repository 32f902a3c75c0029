"""The study's PNG plots, drawn with matplotlib (Agg backend, no display; imported only here and
only when a plot is drawn, so the rest of the study runs without matplotlib)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from synth.errors import ConfigError
from synth.studies.domain_gap.plan import ABLATION_NETS, INPUTS


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | Path) -> Path:
    plt = _pyplot()
    path = Path(path)
    try:
        # a fixed creation date and no software tag: the same figure gives the same bytes
        fig.savefig(path, dpi=100, metadata={"Software": None})
    except OSError as exc:
        raise ConfigError(f"study: cannot write {path} ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)
    return path


def errorbar_plot_png(path: str | Path, x_labels: Sequence[str], series: dict[str, tuple[Sequence[float], Sequence[float]]],
                      xlabel: str, ylabel: str, title: str, size_wh: tuple[int, int] = (760, 480)) -> Path:
    """Markers with error bars (mean ± half width) at evenly spaced categories ``x_labels``,
    joined by lines; each series slightly offset so that bars do not hide each other. A half
    width of 0 draws no bar, an infinite one a bar to the top of the axes; non-finite means are
    left out."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(size_wh[0] / 100, size_wh[1] / 100))
    k = max(1, len(series))
    tops = [m + (e if math.isfinite(e) else 0.0) for ms, es in series.values() for m, e in zip(ms, es) if math.isfinite(m)]
    y1 = max(tops) * 1.1 if tops and max(tops) > 0 else 1.0
    for j, (name, (means, halfs)) in enumerate(series.items()):
        off = (j - (k - 1) / 2) * min(0.08, 0.4 / k)
        pts = [(i + off, m, e if math.isfinite(e) else y1) for i, (m, e) in enumerate(zip(means, halfs)) if math.isfinite(m)]
        if not pts:
            continue
        xs, ms, es = zip(*pts)
        style = {"linestyle": ":" if "SGBM" in name else "-", "linewidth": 1 if "SGBM" in name else 1.8}
        ax.errorbar(xs, ms, yerr=[e if e > 0 else 0.0 for e in es], marker="o", markersize=4, capsize=3,
                    label=name, **style)
    ax.set_xticks(range(len(x_labels)), list(x_labels), rotation=20 if len(x_labels) > 5 else 0, fontsize=8)
    ax.set_ylim(0.0, y1)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    if series:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def line_plot_png(path: str | Path, x: Sequence[float], series: dict[str, Sequence[float]], xlabel: str,
                  ylabel: str, title: str, size_wh: tuple[int, int] = (760, 480)) -> Path:
    """Lines over a numeric x (non-finite y values left out)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(size_wh[0] / 100, size_wh[1] / 100))
    for name, ys in series.items():
        pts = [(a, b) for a, b in zip(x, ys) if math.isfinite(b)]
        if pts:
            ax.plot(*zip(*pts), linewidth=1, label=name)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    if series:
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return _save(fig, path)


# --------------------------------------------------------------------------------------------
# The study's figures
# --------------------------------------------------------------------------------------------


def training_plot(result: dict[str, Any], out: Path) -> Path:
    """Training loss (window means) of every run and replicate."""
    series, xs = {}, None
    for key, r in result["training"].items():
        curve = r.get("loss_curve") or []
        if curve:
            xs = [c[0] for c in curve]
            series[key] = [c[1] for c in curve]
    return line_plot_png(out / "training_loss.png", xs or [0], series, "step", "training loss",
                         "training loss per run and replicate (window means)")


def table_plot(result: dict[str, Any], out: Path) -> Path:
    """Target EPE per table row, on the target and on the target's scenes with the source camera."""
    a = result["analysis"]
    rows = a["target_table"]
    labels = [f"{r['run'].replace('textured', 'tex').replace('speckle', 'spk')}>{r['input']}" for r in rows]
    series = {}
    for key, name in (("target_table", "target"), ("target_scenes_table", "target scenes, source camera")):
        rs = a[key]
        series[name] = ([r["epe"]["estimate"] for r in rs],
                        [max(r["epe"]["estimate"] - r["epe"]["lo"], r["epe"]["hi"] - r["epe"]["estimate"]) for r in rs])
    return errorbar_plot_png(out / "table1_epe.png", labels, series, "trained on > target input", "EPE (px)",
                             "Table 1: target EPE (95 % crossed-bootstrap interval)", size_wh=(900, 480))


def ablation_plot(name: str, label: str, unit: str, ab: dict[str, Any], out: Path) -> Path:
    pts = ab["points"]
    series: dict[str, tuple[list[float], list[float]]] = {}
    for lab in ABLATION_NETS:
        e = [p[lab]["epe"] for p in pts]
        series[lab] = ([x["estimate"] for x in e], [max(x["estimate"] - x["lo"], x["hi"] - x["estimate"]) for x in e])
    for ti in INPUTS:
        series[f"SGBM {ti.upper()}"] = ([p[f"SGBM {ti.upper()}"] for p in pts], [0.0] * len(pts))
    return errorbar_plot_png(out / f"ablation_{name}.png", [f"{p['strength']:g}" for p in pts], series,
                             f"{label} ({unit})", "EPE (px)", f"EPE vs {label} (95 % crossed-bootstrap interval)")
