"""The study's outputs: ``study.json``, ``table.txt`` (:func:`format_table`) and ``study.md``
(:func:`write_report`) with its plots, all from the result dict alone."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from synth.studies.domain_gap.analysis import NO_EFFECT_MARGIN, VERDICTS
from synth.studies.domain_gap.factors import FACTORS
from synth.studies.domain_gap.plan import ABLATION_NETS, TRAIN_RUNS
from synth.studies.domain_gap.report_text import conclusions, cost_section, setup_section
from synth.studies.domain_gap.statistics import ci_text, fmt_p
from synth.io.text import json_text

VERDICT_TEXT = {
    "neutralised": "PPN neutralises it: the RGB-trained network's EPE rises (resolved), the PPN-trained network's "
                   "stays within the margin (or falls)",
    "reduced": "PPN reduces it but does not neutralise it: both rise, the PPN-trained network's rise is resolved smaller",
    "not neutralised": "PPN does not neutralise it: both networks' EPE rise (resolved), and the rises are not resolved apart",
    "PPN only": "it hurts the PPN-trained network only (resolved), the RGB-trained one stays within the margin",
    "harmless": "harmless at these strengths: neither network's EPE rises (both within the margin, or falling)",
    "not resolved": "not resolved: at least one network's change is neither resolved nor inside the margin",
}


def write_outputs(result: dict[str, Any], out: Path) -> None:
    (out / "study.json").write_text(json_text(result, indent=None) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    write_report(result, out)


def _design(o: dict[str, Any]) -> str:
    d = o["comparison"]["design"]
    rep = d["replicates"]
    img = d["images"]
    return (f"{rep if rep is not None else 'no number'} replicates (at the images used) or "
            f"{img if img is not None else 'no number'} images (at the replicates used)")


def format_table(result: dict[str, Any]) -> str:
    """Table 1 on the target (one row per training run and input, SGBM below), the in-domain
    check and the orderings, as plain text."""
    a = result["analysis"]
    cfg = result["config"]
    lines = [f"target: {len(result['samples']['target/rgb'])} scenes; grand mean [95 % crossed-bootstrap interval] over "
             f"{len(cfg['seeds'])} replicates x the scenes",
             f"{'trained on':<28}{'target input':<14}{'EPE px':>22}{'D1 %':>22}{'bad-2 %':>22}"]
    lines.append("-" * len(lines[-1]))
    for r in a["target_table"]:
        lines.append(f"{r['label']:<28}{r['input'].upper():<14}{ci_text(r['epe']):>22}{ci_text(r['d1'], 1):>22}"
                     f"{ci_text(r['bad2'], 1):>22}")
    lines += ["", "in-domain (test split of the run's own domain, own input) vs SGBM:"]
    for run, r in a["in_domain"].items():
        lines.append(f"  {run:<14} EPE {ci_text(r['epe']['net']):>20} (SGBM {r['epe']['sgbm']:.2f})  bad-1 "
                     f"{ci_text(r['bad1']['net'], 1):>20} (SGBM {r['bad1']['sgbm']:.1f})  "
                     f"{'beats SGBM' if r['beats_sgbm'] else 'does NOT beat SGBM'}")
    lines += ["", f"paper's orderings (one-sided crossed bootstrap, Holm over the five, alpha {cfg['tests']['alpha']}):"]
    for o in a["orderings"]:
        c = o["comparison"]
        lines.append(f"  {o['status'].upper():<13} {o['claim']}: {o['a']} - {o['b']} = {ci_text(c)} px, p_holm "
                     f"{fmt_p(o['p_holm'])}, MDE {c['mde']:.3f} px")
    pc = a["positive_control"]
    lines += ["", f"positive control {pc['factor']} {pc['strength']:g}: " + ("resolved" if pc["resolved"] else "NOT resolved")]
    return "\n".join(lines)


def _row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def write_report(result: dict[str, Any], out: Path) -> Path:
    """``study.md`` and its PNG plots, from ``result`` only."""
    from synth.studies.domain_gap.plots import ablation_plot, table_plot, training_plot

    a = result["analysis"]
    cfg = result["config"]
    L = setup_section(result)

    # ---- training
    tr = result["training"]
    L += ["## Training", "",
          f"Every run trains for exactly {cfg['steps']} steps (AdamW, one-cycle learning rate over the run: peak "
          f"{cfg['train']['lr']:g}, annealed linearly towards zero; the final model is the one kept and scored: no "
          f"model selection on a validation split). Replicate k of a run has seed `seeds[k]` and trains on its own "
          f"random {100 * cfg['train_fraction']:g} % of its domain's training split. Settings: "
          f"`{json.dumps(cfg['train'], allow_nan=False)}`.", "",
          _row(["run / replicate", "seed", "train images", "final lr / peak", "final val EPE px", "train s"]),
          _row(["---"] * 6)]
    for key, r in tr.items():
        run, rep = key.split("/")
        n = len(result["replicates"][f"{TRAIN_RUNS[run][0]}/{rep}"]["train_indices"])
        val = r["final_val"]["epe"] if r.get("final_val") else float("nan")
        ratio = r["final_lr"] / r["peak_lr"] if r.get("peak_lr") else float("nan")
        L.append(_row([key, str(r["seed"]), str(n), f"{ratio:.3f}", f"{val:.3f}", f"{r.get('train_seconds', 0):.0f}"]))
    png = training_plot(result, out)
    L += ["", f"![training loss]({png.name})", ""]

    # ---- in-domain
    L += ["## In-domain: every network against SGBM", "",
          "Each network on its own domain's test split and input, against SGBM on the same images and input "
          "(one-sided crossed bootstrap: the network better; Holm over the networks and metrics).", "",
          _row(["run", "domain / input", "EPE px", "SGBM EPE", "bad-1 %", "SGBM bad-1", "D1 %", "SGBM D1",
                "p_holm EPE / bad-1", "beats SGBM"]), _row(["---"] * 10)]
    for run, r in a["in_domain"].items():
        L.append(_row([run, f"{r['domain']} / {r['input'].upper()}", ci_text(r["epe"]["net"]), f"{r['epe']['sgbm']:.2f}",
                       ci_text(r["bad1"]["net"], 1), f"{r['bad1']['sgbm']:.1f}", ci_text(r["d1"]["net"], 1),
                       f"{r['d1']['sgbm']:.1f}", f"{fmt_p(r['epe']['p_holm'])} / {fmt_p(r['bad1']['p_holm'])}",
                       "**yes**" if r["beats_sgbm"] else "**no**"]))
    L.append("")

    # ---- tables
    for key, title, what in (("target_table", "Table 1 on the cross-scene target", "the target's scenes through the "
                              "target's camera and projector"),
                             ("target_scenes_table", "The target's scenes through the source's camera",
                              "the target's scenes with the source's (nominal) camera and projector: the scene shift alone")):
        L += [f"## {title}", "", f"{what.capitalize()}; grand mean over replicates and scenes [95 % crossed-bootstrap "
              "interval]; SGBM is deterministic (one value).", "",
              _row(["method", "trained on", "input", "EPE px", "D1 %", "bad-2 %", "σ seed / scene / residual (EPE)"]),
              _row(["---"] * 7)]
        for r in a[key]:
            comp = r.get("components")
            vc = f"{comp['seed'] ** 0.5:.2f} / {comp['scene'] ** 0.5:.2f} / {comp['residual'] ** 0.5:.2f}" if comp else ""
            L.append(_row(["SGBM" if r["run"] == "sgbm" else "small", r["label"], r["input"].upper(), ci_text(r["epe"]),
                           ci_text(r["d1"], 1), ci_text(r["bad2"], 1), vc]))
        L.append("")
    png = table_plot(result, out)
    L += [f"![Table 1]({png.name})", "", "### Scene shift and device shift", "",
          _row(["run (own input)", "in-domain EPE", "target scenes, source camera", "target", "target / in-domain",
                "device shift (target - target scenes) px", "p (device shift > 0)"]), _row(["---"] * 7)]
    for run, s in a["shifts"].items():
        L.append(_row([f"{run} ({s['input'].upper()})", f"{s['in_domain']:.2f}", f"{s['target_scenes']:.2f}",
                       f"{s['target']:.2f}", f"{s['target_ratio']:.2f}x", ci_text(s["device_shift"]),
                       fmt_p(s["device_shift"]["p_greater"])]))
    L.append("")

    # ---- orderings
    L += ["## The paper's orderings", "",
          f"One-sided tests in the paper's direction on the target EPE (crossed bootstrap over replicates and scenes, "
          f"{cfg['tests']['draws']} draws; rows of one run on two inputs are paired by replicate), Holm-corrected over "
          f"the five; the reverse tests likewise. α = {cfg['tests']['alpha']}. A 'best' / 'worst' claim is tested "
          "against every other row (intersection-union); the comparison shown is the closest rival. MDE: the "
          f"smallest true difference this design detects with {100 * cfg['tests']['power']:g} % power at α/5; "
          "'would resolve': the replicates or scenes at which the observed difference reaches the MDE.", "",
          _row(["claim", "status", "A - B", "Δ EPE px [95 %]", "p", "p_holm", "p_holm reverse", "MDE px",
                "would resolve at"]), _row(["---"] * 9)]
    for o in a["orderings"]:
        c = o["comparison"]
        L.append(_row([o["claim"], f"**{o['status']}**", f"{o['a']} - {o['b']}", ci_text(c, 3), fmt_p(o["p"]),
                       fmt_p(o["p_holm"]), fmt_p(o["p_reverse_holm"]), f"{c['mde']:.3f}",
                       "—" if o["status"] != "not resolved" else _design(o)]))
    L += ["", "The same tests on the target's scenes seen by the source camera (scene shift only):", "",
          _row(["claim", "status", "Δ EPE px [95 %]", "p_holm", "MDE px"]), _row(["---"] * 5)]
    for o in a["orderings_target_scenes"]:
        L.append(_row([o["claim"], o["status"], ci_text(o["comparison"], 3), fmt_p(o["p_holm"]),
                       f"{o['comparison']['mde']:.3f}"]))
    L += ["", "Scene x arm interaction of each ordering's comparison (σ, px): " + ", ".join(
        f"{o['a']} vs {o['b']} {o['comparison']['components'].get('scene_x_arm', 0.0) ** 0.5:.3f}"
        + (" (paired by replicate)" if o["comparison"]["paired"] else "") for o in a["orderings"]) + ".", ""]

    # ---- positive control and ablation
    pc = a["positive_control"]
    L += ["## Positive control", "",
          f"{FACTORS[pc['factor']].label} at {pc['strength']:g} {FACTORS[pc['factor']].unit}: a factor whose harm is known "
          f"(a vertical misalignment of several speckle cells and of more than one row of the network's 1/4-resolution "
          f"features decorrelates the rows the matchers compare). It must "
          f"come out resolved as harmful for both ablation networks: **{'resolved' if pc['resolved'] else 'NOT resolved'}**.", ""]
    for lab, v in pc["nets"].items():
        L.append(f"- {lab}: Δ EPE {ci_text(v, 3)} px, p(harm) {fmt_p(v['p_harm'])}, MDE {v['mde']:.3f} px")
    L += ["", "## Factor ablation", "",
          "Each factor alone, in physical units, on the target's scenes with the source's devices at an ambient ratio of "
          f"{cfg['ablation_ambient_ratio']:g} (the scenes rendered once at {max(cfg['factors'].get('ambient', [0]) or [0]):g} "
          "and scaled down; render-time factors re-rendered). Networks: "
          + ", ".join(f"{lab} = {run} on {inp.upper()}" for lab, (run, inp) in ABLATION_NETS.items())
          + ". Δ = EPE at the strength - EPE at zero on the same networks and scenes (crossed bootstrap of the difference); "
          f"'no change' = the interval inside ±{100 * NO_EFFECT_MARGIN:g} % of the EPE at zero. Render noise: the "
          "largest render / sensor noise ratio (image, phase) at the point (it must stay below 0.5).", "",
          _row(["factor", "strongest", "RGB-trained Δ px", "PPN-trained Δ px", "SGBM RGB Δ", "SGBM PPN Δ", "verdict"]),
          _row(["---"] * 7)]
    for name, ab in a["ablation"].items():
        f, p0, p1 = FACTORS[name], ab["points"][0], ab["points"][-1]
        L.append(_row([f.label, f"{p1['strength']:g} {f.unit}", ci_text(p1["RGB-trained"]["delta"]),
                       ci_text(p1["PPN-trained"]["delta"]), f"{p1['SGBM RGB'] - p0['SGBM RGB']:+.2f}",
                       f"{p1['SGBM PPN'] - p0['SGBM PPN']:+.2f}", ab["verdict"]["verdict"]]))
    L.append("")
    nb = result["noise_budget"]["ablation"]
    for name, ab in a["ablation"].items():
        f = FACTORS[name]
        pts = ab["points"]
        meas = any("measured" in p for p in pts)
        L += [f"### {f.label} (`{name}`)", "", f.doc + ".", "",
              _row([f"strength ({f.unit})"] + ([f.measure_unit] if meas else []) + ["render / sensor noise"]
                   + [f"{lab} EPE" for lab in ABLATION_NETS] + [f"{lab} Δ (p harm)" for lab in ABLATION_NETS]
                   + ["SGBM RGB", "SGBM PPN"]),
              _row(["---"] * (6 + len(ABLATION_NETS) * 2 - 2 + (1 if meas else 0)))]
        for p in pts:
            b = nb.get(p["point"])
            noise = f"{b['image_ratio']:.2f} / {b['phase_ratio']:.2f}" if b else "(own render)"
            L.append(_row([f"{p['strength']:g}"] + ([f"{p.get('measured', float('nan')):.2f}"] if meas else []) + [noise]
                          + [ci_text(p[lab]["epe"]) for lab in ABLATION_NETS]
                          + [f"{ci_text(p[lab]['delta'])} ({fmt_p(p[lab]['delta']['p_harm'])})" for lab in ABLATION_NETS]
                          + [f"{p['SGBM RGB']:.2f}", f"{p['SGBM PPN']:.2f}"]))
        png = ablation_plot(name, f.label, f.unit, ab, out)
        L += ["", f"Verdict: {VERDICT_TEXT[ab['verdict']['verdict']]}.", "", f"![{name}]({png.name})", ""]

    L += ["## Conclusions", ""] + [f"- {c}" for c in conclusions(result, VERDICT_TEXT, VERDICTS)] + [""]
    L += cost_section(result)
    path = out / "study.md"
    path.write_text("\n".join(L) + "\n", encoding="utf-8")
    return path
