"""The outputs of ``synth fit``: ``fitted.yaml`` (the config overlay), ``fit.json`` (every
estimate with its uncertainty and fit residual, the statistics, the closure) and ``report.md``
with its plots (photon transfer, response per primary, edge spread and MTF50 against depth,
modulation against depth, vignetting)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from synth.fit.blocks import FIT_BLOCKS
from synth.fit.engine import FitOutcome
from synth.fit.parameters import FIT_PARAMETERS, round_trip_errors
from synth.fit.plots import Series, plot_png

__all__ = ["write_fit_outputs"]


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        return f"{v:.5g}"
    if isinstance(v, (list, tuple)):
        if len(v) > 3 and isinstance(v[0], (list, tuple)) and len(v) > 4:
            return f"{len(v)} rows"
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def overlay_yaml(overlay: dict[str, Any], header: list[str]) -> str:
    lines = [f"# {h}" for h in header]
    body = {}
    for k, v in overlay.items():
        body[k] = v
    text = yaml.safe_dump(body, sort_keys=False, default_flow_style=None, width=140)
    return "\n".join(lines) + "\n" + text


def _plots(folder: Path, outcome: FitOutcome, closure: dict[str, Any] | None) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    out: dict[str, str] = {}
    res = outcome.results
    s = res.get("sensor")
    if s is not None and s.fitted:
        m = s.model
        series = []
        for p, col in (("R", "R"), ("G1", "G"), ("G2", "G"), ("B", "B")):
            idx = [i for i, q in enumerate(m["planes"]) if q == p]
            series.append(Series([m["ptc_x_dn"][i] for i in idx], [m["ptc_var_dn2"][i] for i in idx], f"plane {p}", col,
                                 line=False, marker=True))
        xmax = max(m["ptc_x_dn"])
        series.append(Series([0, m["limit_dn"]], [0, m["gain"] * m["limit_dn"]], f"K = {m['gain']:.4g} DN/e-", "k"))
        if closure and (closure.get("sensor") or {}).get("closure_statistics"):
            cs = closure["sensor"]["closure_statistics"]
            xs = [q["mean"] - cs["dark"][q["plane"]]["mean"] for q in cs["ptc"]]
            vs = [q["var"] - cs["dark"][q["plane"]]["var"] for q in cs["ptc"]]
            series.append(Series(xs, vs, "closure (fitted)", "orange", line=False, marker=True))
        plot_png(folder / "photon_transfer.png", series, "mean - dark (DN)", "temporal variance (DN^2)",
                 f"Photon transfer (EMVA 1288), fit up to {m['limit_dn']:.0f} DN of {xmax:.0f}")
        out["photon_transfer"] = "plots/photon_transfer.png"
    r = res.get("response")
    if r is not None and r.fitted:
        m = r.model
        d = np.asarray(m["drive"])
        dd = np.linspace(0, 1, 101)
        series = []
        for k, p in enumerate("RGB"):
            series.append(Series(d, m["measured"][k], f"{p} measured", p, line=False, marker=True))
            series.append(Series(dd, dd ** m["gamma"][k], f"{p} gamma {m['gamma'][k]:.3f}", p))
        if closure and (closure.get("response") or {}).get("closure_statistics"):
            from synth.fit.response import _projected

            cst = closure["response"]["closure_statistics"]
            for p in "RGB":
                series.append(Series(cst["curves"][p]["drive"], _projected(cst["curves"][p]), f"{p} closure", "orange",
                                     line=False, marker=True))
        plot_png(folder / "response.png", series, "drive (0..1)", "relative light", "Projector response per primary")
        out["response"] = "plots/response.png"
    ln = res.get("lens")
    if ln is not None and ln.model.get("per_depth"):
        pd = ln.model["per_depth"]
        series = []
        for i, d in enumerate(pd):
            c = ("R", "orange", "G", "cyan", "B", "purple", "k", "grey")[i % 8]
            series.append(Series(d["bins_px"], d["esf"], f"{d['z_m']:g} m", c, line=False, marker=True))
            series.append(Series(d["bins_px"], d["esf_model"], "", c))
        plot_png(folder / "edge_spread.png", series, "distance from the edge (px)", "light fraction",
                 "Edge spread per depth (markers: measured, lines: fitted model)")
        z = [d["z_m"] for d in pd]
        series = [Series(z, [d["mtf50"] if d["mtf50"] is not None else float("nan") for d in pd], "measured", "k",
                         marker=True),
                  Series(z, [d["mtf50_model"] if d["mtf50_model"] is not None else float("nan") for d in pd], "model",
                         "orange", marker=True)]
        if closure and (closure.get("lens") or {}).get("closure_statistics"):
            cl = closure["lens"]["closure_statistics"]["per_depth"]
            series.append(Series([d["z_m"] for d in cl], [d["mtf50"] if d["mtf50"] else float("nan") for d in cl],
                                 "closure", "G", marker=True))
        plot_png(folder / "mtf50_vs_depth.png", series, "depth (m)", "MTF50 (cycles/px)",
                 "ISO 12233 e-SFR: MTF50 against depth", log_x=True)
        out["edge_spread"] = "plots/edge_spread.png"
        out["mtf50_vs_depth"] = "plots/mtf50_vs_depth.png"
    pf = res.get("projector_focus")
    if pf is not None and pf.statistics.get("per_depth"):
        st = pf.statistics["per_depth"]
        series = [Series([d["z_m"] for d in st], [d["modulation"] for d in st], "measured", "k", line=False, marker=True)]
        if pf.model.get("modulation_model"):
            series.append(Series(pf.model["z_m"], pf.model["modulation_model"], "fitted model", "orange"))
        if closure and (closure.get("projector_focus") or {}).get("closure_statistics"):
            cl = closure["projector_focus"]["closure_statistics"]["per_depth"]
            series.append(Series([d["z_m"] for d in cl], [d["modulation"] for d in cl], "closure", "G", marker=True))
        plot_png(folder / "modulation_vs_depth.png", series, "depth (m)", "fringe modulation A1/A0",
                 "Fringe modulation against depth", log_x=True)
        out["modulation_vs_depth"] = "plots/modulation_vs_depth.png"
    v = res.get("vignetting")
    if v is not None and v.fitted:
        from synth.camera.optics import mechanical_vignetting

        st = v.statistics["rings"]
        series = []
        for i, (p, ring) in enumerate(st.items()):
            sc = v.model["scales"][i]
            series.append(Series(ring["r"], np.asarray(ring["mean"]) / sc, f"plane {p}", "RGGB"[i] if i < 4 else "k",
                                 line=False, marker=True))
        rr = np.linspace(0, 1, 101)
        series.append(Series(rr, mechanical_vignetting(rr, v.model["loss"], v.model["onset"]), "fitted", "k"))
        plot_png(folder / "vignetting.png", series, "radius / corner radius", "mechanical term",
                 "Vignetting (flat field over cos^4)")
        out["vignetting"] = "plots/vignetting.png"
    return out


def write_fit_outputs(folder: Path, outcome: FitOutcome, meta: dict[str, Any], closure: dict[str, Any] | None,
                      truth: dict[str, Any] | None) -> dict[str, Any]:
    """Write fitted.yaml, fit.json, report.md and plots/ into ``folder``; returns fit.json's data."""
    from synth.io.text import write_json

    est = outcome.estimates()
    left_out = {k: e["reason"] for k, e in est.items() if not e["fitted"]}
    header = [f"synth fit: config overlay fitted from {meta.get('captures')} (over {meta.get('config')})",
              f"use: synth generate --config {meta.get('config')} --set-file {folder.name}/fitted.yaml ...",
              "not fitted (the config's values stay): " + (", ".join(sorted(left_out)) if left_out else "none")]
    (folder / "fitted.yaml").write_text(overlay_yaml(outcome.overlay, header), encoding="utf-8")
    plots = _plots(folder / "plots", outcome, closure)
    rt = round_trip_errors(est, truth) if truth else None
    data = {
        "schema_version": 1,
        **meta,
        "estimates": est,
        "fitted_yaml": outcome.overlay,
        "left_out": left_out,
        "blocks": {n: {"fitted": r.fitted, "reason": r.reason, "notes": r.notes, "statistics": r.statistics,
                       "model": r.model} for n, r in outcome.results.items()},
        "closure": closure,
        "round_trip": rt,
        "plots": plots,
        "timing_s": outcome.timing_s,
    }
    write_json(folder / "fit.json", data)
    (folder / "report.md").write_text(report_markdown(outcome, meta, closure, rt, plots, left_out), encoding="utf-8")
    return data


def report_markdown(outcome: FitOutcome, meta: dict[str, Any], closure: dict[str, Any] | None,
                    rt: dict[str, Any] | None, plots: dict[str, str], left_out: dict[str, str]) -> str:
    est = outcome.estimates()
    lines = [f"# synth fit: {meta.get('captures')}", "",
             f"Config: `{meta.get('config')}`. Captures: `{meta.get('captures')}` "
             f"({meta.get('n_captures')} frames, {meta.get('width_px')}x{meta.get('height_px')} px). "
             f"Use the result with `synth generate --config {meta.get('config')} --set-file fitted.yaml`.", ""]
    lines += ["## Estimates", "", "| block | key | value | ± 1σ | fit residual | in fitted.yaml |", "|---|---|---|---|---|---|"]
    for name, r in outcome.results.items():
        for e in r.estimates:
            j = est[e.key]
            val = _fmt(e.value) if e.key != "rig.projector.response.lut" else f"{len(e.value)} rows" if e.value else "–"
            lines.append(f"| {name} | `{e.key}` | {val} | {_fmt(e.uncertainty) if e.key != 'camera.sensor.crosstalk_matrix' else 'see fit.json'} "
                         f"| {_fmt(e.residual)} | {'yes' if j['in_fitted_yaml'] else 'no'} |")
    lines += ["", "## Not fitted", ""]
    if left_out:
        lines += [f"- `{k}`: {v}" for k, v in sorted(left_out.items())]
        lines += ["", "These keys are not in `fitted.yaml`: the config's values stay (no default was put in their place)."]
    else:
        lines.append("Every parameter was fitted.")
    notes = [(n, x) for n, r in outcome.results.items() for x in r.notes]
    ests_notes = [(e.key, e.note) for r in outcome.results.values() for e in r.estimates if e.note and e.fitted]
    if notes or ests_notes:
        lines += ["", "## How each was measured", ""]
        lines += [f"- {n}: {x}" for n, x in notes]
        lines += [f"- `{k}`: {x}" for k, x in ests_notes]
    if rt:
        lines += ["", "## Round trip against truth.yaml", "", "| key | error | target | met |", "|---|---|---|---|"]
        for k, r in rt.items():
            if not r["fitted"]:
                lines.append(f"| `{k}` | not fitted ({r['reason']}) | {r['target_text']} | no |")
            else:
                e = FIT_PARAMETERS[k].format_error(r["error"])
                met = "–" if r["met"] is None else ("yes" if r["met"] else "**no**")
                lines.append(f"| `{k}` | {e} | {r['target_text']} | {met} |")
    if closure:
        lines += ["", "## Closure: the protocol simulated again with the fitted parameters", "",
                  "Each fitted block's statistics from the captures against the same statistics of a simulation with "
                  "`fitted.yaml` over the config (another noise seed).", "", "| block | statistic | residual |", "|---|---|---|"]
        for name, c in closure.items():
            if name.startswith("_"):
                continue
            if c.get("unavailable"):
                lines.append(f"| {name} | not available | {c['unavailable']} |")
            for k, v in c["residuals"].items():
                lines.append(f"| {name} | {k} | {_fmt(v)} |")
        cost = closure.get("_cost", {})
        lines += ["", f"Closure cost: {cost.get('renders', 0)} renders, {cost.get('total_s', 0):.0f} s."]
    if plots:
        lines += ["", "## Plots", ""]
        for name, path in plots.items():
            lines += [f"### {name.replace('_', ' ')}", "", f"![{name}]({path})", ""]
    lines += ["", "## Blocks", ""]
    for name, b in FIT_BLOCKS.items():
        r = outcome.results.get(name)
        state = "fitted" if r is not None and r.fitted else f"not fitted: {r.reason if r else '?'}"
        lines.append(f"- **{name}** ({b.doc}): {state}")
    timing = meta.get("timing_s", {})
    if timing:
        lines += ["", "Time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timing.items()) + "."]
    return "\n".join(lines) + "\n"
