"""The study's report: ``table.txt`` (:func:`format_table`), ``study.md`` (:func:`write_report`)
with its plots (:mod:`synth.studies.domain_gap.plots`), the plain-word conclusions and the
full mode's cost estimate."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from synth.studies.domain_gap.data import _resolve_config
from synth.studies.domain_gap.plan import ABLATION_NETS, STUDY_MODES, StudyConfig
from synth.studies.domain_gap.plots import ablation_plot, table_plot, training_plot
from synth.studies.domain_gap.statistics import NO_EFFECT_MARGIN, MeanCI, compare


# Full-mode runtime estimate
# --------------------------------------------------------------------------------------------


def full_mode_estimate(result: dict[str, Any], full: StudyConfig) -> dict[str, Any]:
    """Runtime of ``full`` on this machine's CPU, extrapolated from the per-unit costs this run
    measured (an estimate: renders and development scale with pixels x spp, training steps with
    crop area x batch x model width², scoring with pixels). Not a GPU figure."""
    import yaml

    cfg = result["config"]
    quick_yaml = yaml.safe_load(_resolve_config(cfg["generate_config"]).read_text(encoding="utf-8"))
    full_yaml = yaml.safe_load(_resolve_config(full.generate_config).read_text(encoding="utf-8"))
    q_scale, f_scale = quick_yaml["rig"]["resolution_scale"], full_yaml["rig"]["resolution_scale"]
    px_ratio = (f_scale / q_scale) ** 2
    spp = lambda y: y.get("render", {}).get("projector_spp", 16) + y.get("render", {}).get("ambient_spp", 4)  # noqa: E731
    spp_ratio = spp(full_yaml) / spp(quick_yaml)
    rendered = sum(r["rendered_now"] for r in result["renders"])
    render_s = [r["seconds"] / r["rendered_now"] for r in result["renders"] if r["rendered_now"]]
    per_render = float(np.mean(render_s)) * cfg["workers"] if render_s else float("nan")  # CPU-seconds of one sample
    sweep_units = sum(s["num_samples"] for s in result["sweeps"])
    per_develop = result["timings_s"]["sweeps"] * cfg["workers"] / max(sweep_units, 1)
    steps = [r["stop_step"] for run in result["training"].values() for r in run.values()]
    tsec = [r["train_seconds"] for run in result["training"].values() for r in run.values()]
    per_step = float(np.sum(tsec) / np.sum(steps))
    qt, ft = cfg["train"], asdict(full)["train"]
    width = lambda t: t.get("model_kwargs", {}).get("channels", 32)  # noqa: E731
    step_ratio = (ft["crop_hw"][0] * ft["crop_hw"][1] * ft["batch"] / (qt["crop_hw"][0] * qt["crop_hw"][1] * qt["batch"])
                  * (width(ft) / width(qt)) ** 2)
    per_image = result["score_seconds"] / max(result["score_images"], 1)
    n_gamma = len([s for s in full.factors.get("projector_gamma", ()) if s != 1.0])
    n_render = full.num_source + full.num_target * (2 + n_gamma)
    n_points = sum(len(v) for v in full.factors.values())
    n_runs = len(full.runs) * len(full.seeds)
    n_images = (n_runs * full.num_source * 0.2 + len(full.seeds) * 6 * full.num_target
                + n_points * full.num_target * (2 * len(full.seeds) + 2))
    parts = {
        "render_cpu_h": n_render * per_render * px_ratio * spp_ratio / 3600,
        "sweeps_cpu_h": (full.num_source + full.num_target * (1 + n_points)) * per_develop * px_ratio / 3600,
        "training_cpu_h_at_cap": n_runs * full.plateau.max_steps * per_step * step_ratio / 3600,
        "scoring_cpu_h": n_images * per_image * px_ratio / 3600,
    }
    return {
        "command": "synth study --mode full --out DIR",
        "units": {"renders": n_render, "ablation_points": n_points, "runs": n_runs,
                  "steps_cap_per_run": full.plateau.max_steps, "scored_images": int(n_images)},
        "measured_here": {"render_cpu_s_per_sample": per_render, "develop_cpu_s_per_sample": per_develop,
                          "train_s_per_step": per_step, "score_s_per_image": per_image,
                          "samples_rendered": rendered},
        "ratios": {"pixels": px_ratio, "spp": spp_ratio, "train_step": step_ratio},
        "cpu_hours": parts,
        "note": ("estimate, linear extrapolation of this run's measured per-unit CPU costs; the GPU speed-up of "
                 "training and scoring was not measured (no GPU lent); rendering stays on the CPU (Mitsuba LLVM) "
                 "unless a CUDA variant is configured"),
    }


# --------------------------------------------------------------------------------------------
# Text table, plots, report
# --------------------------------------------------------------------------------------------


def _ci(d: dict[str, Any], digits: int = 2) -> str:
    return MeanCI.from_dict(d).text(digits)


def format_table(result: dict[str, Any]) -> str:
    """Table 1 layout (target scenes): one row per (training domain, target input), SGBM below,
    then the in-domain scores, the degradation ratios and the orderings."""
    n = len(result["config"]["seeds"])
    head = f"{'method':<7}{'trained on':<30}{'validated on':<14}{'EPE px':>16}{'D1 %':>16}"
    lines = [f"target: {result['num_target_samples']} unseen scenes; mean ± 95 % CI over {n} seeds", head, "-" * len(head)]
    for r in result["rows"]:
        lines.append(f"{r['method']:<7}{r['train_label']:<30}{'target ' + r['eval_input'].upper():<14}"
                     f"{_ci(r['epe']):>16}{_ci(r['d1'], 1):>16}")
    lines += ["", "in-domain (source test split):"]
    for name, s in result["source"].items():
        lines.append(f"  {name:<14} EPE {_ci(s['epe']):>14} px   SGBM {s['sgbm_epe']:.2f} px   "
                     f"{'beats SGBM' if s['beats_sgbm'] else 'does NOT beat SGBM'}")
    lines += ["", "cross-domain degradation (target EPE / in-domain EPE, own input):"]
    for k, v in result["degradation"].items():
        lines.append(f"  {k:<14} {_ci(v['ratio'])}x")
    lines += ["", "paper's orderings (target EPE; CIs must separate):"]
    for o in result["orderings"]:
        lines.append(f"  {o['status'].upper():<13} {o['claim']}: {o['a']} {_ci(o['a_epe'])} vs {o['b']} {_ci(o['b_epe'])} px")
    return "\n".join(lines)



def _fmt_s(x: float) -> str:
    return f"{x:g}"


VERDICT_TEXT = {
    "neutralised": "PPN neutralises it: the RGB-trained network's EPE rises (resolved), the PPN-trained network's "
                   "stays within the margin (or falls)",
    "reduced": "PPN reduces it but does not neutralise it: both rise, the PPN-trained network's rise is resolved smaller",
    "not neutralised": "PPN does not neutralise it: both networks' EPE rise (resolved), and the rises are not resolved apart",
    "PPN only": "it hurts the PPN-trained network only (resolved), the RGB-trained one stays within the margin",
    "harmless": "harmless at these strengths: neither network's EPE rises (both within the margin, or falling)",
    "not resolved": "not resolved: at least one network's change has an interval too wide to call (the seeds disagree)",
}


def _verdict_line(a: dict[str, Any]) -> str:
    v = a["verdict"]
    pts = a["points"]
    return (f"{VERDICT_TEXT[v['verdict']]}. At the strongest level ({_fmt_s(pts[-1]['strength'])} {a['unit']}): "
            f"RGB-trained Δ {_ci(v['strongest_delta_rgb'])} px ({v['rgb_effect']}), PPN-trained Δ "
            f"{_ci(v['strongest_delta_ppn'])} px ({v['ppn_effect']}); margin ±{v['margin_px']['RGB-trained']:.2f} / "
            f"±{v['margin_px']['PPN-trained']:.2f} px")


def write_report(result: dict[str, Any], out: Path) -> Path:
    """``study.md`` and its PNG plots, from ``result`` only."""
    cfg = result["config"]
    n_seeds = len(cfg["seeds"])
    nom = result["nominal_camera"]
    L: list[str] = []
    t = result["timings_s"]
    ld = result["load"]
    L += ["# Domain-gap study", "",
          f"Mode settings: {nom['width_px']}x{nom['height_px']} px (fx {nom['fx_px']:.1f} px), "
          f"{cfg['num_source']} source scenes (seed {cfg['source_seed']}), {cfg['num_target']} unseen target scenes "
          f"(seed {cfg['target_seed']}), {n_seeds} training seeds per row {list(cfg['seeds'])}, masks `{cfg['masks']}`, "
          f"render config `{cfg['generate_config']}`{' + ' + ', '.join(cfg['generate_overrides']) if cfg['generate_overrides'] else ''}. "
          f"All network figures are the mean over seeds ± the 95 % Student-t half width "
          f"(t_0.975,{n_seeds - 1} · s/√{n_seeds}); SGBM has no seed and is exact.", "",
          f"Wall time of this invocation {t['total'] / 60:.1f} min on {ld['cores']} cores ({result['device']}; "
          f"{sum(r['rendered_now'] for r in result['renders'])} samples rendered now, stages already complete are "
          f"skipped on a resumed run): "
          + ", ".join(f"{k} {v:.0f} s" for k, v in t.items() if k != "total") + ". "
          f"1-min load average during the run: mean {ld['loadavg_1min_mean']:.2f}, max {ld['loadavg_1min_max']:.2f} "
          f"(start {ld['loadavg_at_start'][0]:.2f}); the study itself used {ld['study_cores_used_mean']:.2f} cores on "
          f"average, so other work added about {ld['other_load_estimate']:.2f}.", "",
          "The intervals cover the training seeds only: every seed is scored on the same scenes, so the "
          "scene sampling is not in them.", ""]

    # ---- training
    L += ["## Training", "",
          f"Plateau rule: validate on the in-domain val split every {cfg['plateau']['val_every_steps']} steps; stop "
          f"when the best EPE of the last {cfg['plateau']['window_evals']} validations improves on the best before them "
          f"by less than {100 * cfg['plateau']['min_rel_improvement']:g} % (after {cfg['plateau']['min_steps']} steps), "
          f"or at the cap of {cfg['plateau']['max_steps']} steps (the one-cycle schedule's length). "
          f"Training: {json.dumps(cfg['train'])}.", "",
          "The model kept is the checkpoint of the best validation EPE (the val split selects it; the test split "
          "and the target score it).", "",
          "| run | seed | stopped at | reason | kept step | best val EPE px | train s |", "|---|---|---|---|---|---|---|"]
    n_plateau = n_runs = 0
    for name, seeds in result["training"].items():
        for seed, r in seeds.items():
            n_runs += 1
            n_plateau += r["plateaued"]
            L.append(f"| {name} | {seed} | {r['stop_step']} | {r['stop_reason']} | {r['selected_step']} | "
                     f"{r['best_val_epe']:.3f} | {r['train_seconds']:.0f} |")
    curve_png = training_plot(result, out)
    L += ["", f"{n_plateau} of {n_runs} runs met the plateau rule; the others stopped at the step cap. "
          f"![validation curves]({curve_png.name})", ""]
    L += ["In-domain scores (test split of each run's own source domain, its own input) against SGBM on the same images:", "",
          "| run | domain / input | EPE px | D1 % | SGBM EPE px | SGBM D1 % | beats SGBM (CI) |", "|---|---|---|---|---|---|---|"]
    for name, s in result["source"].items():
        L.append(f"| {name} | {s['domain']} / {s['input'].upper()} | {_ci(s['epe'])} | {_ci(s['d1'], 1)} | {s['sgbm_epe']:.2f} | "
                 f"{s['sgbm_d1']:.1f} | {'yes' if s['beats_sgbm'] else 'no'} |")
    L.append("")

    # ---- table 1
    ts = result["target_settings"]
    L += ["## Table 1 on the real-like target", "",
          f"Target: the {result['num_target_samples']} unseen scenes rendered with `{json.dumps(ts['render'])}` and "
          f"developed with `{json.dumps(ts['sweep'])}`"
          + (" (measured: " + ", ".join(f"{k} {v:.2f}" for k, v in result.get("target_measured", {}).items()) + ")"
             if result.get("target_measured") else "") + ".", "",
          "| method | trained on | validated on | EPE px | D1 % |", "|---|---|---|---|---|"]
    for r in result["rows"]:
        L.append(f"| {r['method']} | {r['train_label']} | target {r['eval_input'].upper()} | {_ci(r['epe'])} | {_ci(r['d1'], 1)} |")
    table_png = table_plot(result, out)
    L += ["", f"![Table 1]({table_png.name})", "", "Cross-domain degradation (target EPE / in-domain EPE, own input, per seed):", ""]
    for k, v in result["degradation"].items():
        L.append(f"- {k}: {_ci(v['ratio'])}x")
    L += ["", "### The paper's orderings", "",
          "An ordering holds or fails only when the 95 % intervals separate; otherwise it is not resolved.", "",
          "| claim | status | A | EPE A | B | EPE B |", "|---|---|---|---|---|---|"]
    for o in result["orderings"]:
        L.append(f"| {o['claim']} | **{o['status']}** | {o['a']} | {_ci(o['a_epe'])} | {o['b']} | {_ci(o['b_epe'])} |")
    L.append("")

    # ---- ablation
    L += ["## Factor ablation", "",
          "Each factor alone on the unseen scenes, the rest of the camera and projector nominal. Networks: "
          + ", ".join(f"{lab} = {run} scored on {ti.upper()}" for lab, (run, ti) in ABLATION_NETS.items())
          + f". Δ = EPE at the strength − EPE at zero, per seed (paired), mean ± CI. "
          "Everything except the projector gamma is a sweep of the same render; the gamma needs re-renders. "
          f"A change counts as none when its interval lies within ±{100 * NO_EFFECT_MARGIN:g} % of the network's EPE "
          "at zero strength.", "",
          "| factor | strongest | RGB-trained Δ px | PPN-trained Δ px | SGBM RGB Δ | SGBM PPN Δ | verdict |",
          "|---|---|---|---|---|---|---|"]
    for name, a in result["ablation"].items():
        v, p0, p1 = a["verdict"], a["points"][0], a["points"][-1]
        L.append(f"| {a['label']} | {_fmt_s(p1['strength'])} {a['unit']} | {_ci(v['strongest_delta_rgb'])} | "
                 f"{_ci(v['strongest_delta_ppn'])} | {p1['SGBM RGB'] - p0['SGBM RGB']:+.2f} | "
                 f"{p1['SGBM PPN'] - p0['SGBM PPN']:+.2f} | {v['verdict']} |")
    L.append("")
    for name, a in result["ablation"].items():
        pts = a["points"]
        L += [f"### {a['label']} (`{name}`)", "", a["doc"] + ".", ""]
        meas = any("measured" in p for p in pts)
        head = f"| strength ({a['unit']}) |" + (f" {a['measure_unit']} |" if meas else "") + " how |"
        head += "".join(f" {lab} EPE | {lab} Δ |" for lab in ABLATION_NETS) + " SGBM RGB | SGBM PPN |"
        L += [head, "|" + "---|" * (head.count("|") - 1)]
        for p in pts:
            row = f"| {_fmt_s(p['strength'])} |" + (f" {p.get('measured', float('nan')):.2f} |" if meas else "") + f" {p['how']} |"
            row += "".join(f" {_ci(p[lab]['epe'])} | {_ci(p[lab]['delta'])} |" for lab in ABLATION_NETS)
            row += f" {p['SGBM RGB']:.2f} | {p['SGBM PPN']:.2f} |"
            L.append(row)
        png = ablation_plot(name, a, out)
        L += ["", f"Verdict: {_verdict_line(a)}.", "", f"![{name}]({png.name})", ""]

    # ---- conclusions
    L += ["## Conclusions", ""] + [f"- {c}" for c in conclusions(result)] + [""]

    # ---- full mode
    fm = result["full_mode_estimate"]
    ch = fm["cpu_hours"]
    L += ["## Full mode", "", f"Command: `{fm['command']}` (the `full` preset: render config "
          f"`{STUDY_MODES['full'].generate_config}`, {STUDY_MODES['full'].num_source} source / "
          f"{STUDY_MODES['full'].num_target} target scenes, {len(STUDY_MODES['full'].seeds)} seeds, the built-in model "
          f"at {json.dumps(asdict(STUDY_MODES['full'])['train'])}, cap {STUDY_MODES['full'].plateau.max_steps} steps). "
          f"Units: {json.dumps(fm['units'])}.", "",
          f"Estimated CPU hours on this machine (from this run's measured per-unit costs, ratios {json.dumps({k: round(v, 2) for k, v in fm['ratios'].items()})}): "
          + ", ".join(f"{k} {v:.1f}" for k, v in ch.items()) + f". Note: {fm['note']}.", "",
          "For IGEV / RAFT-Stereo-scale training, export the study's domains (`synth export DIR/renders/source "
          "--layout sceneflow --image ppn`, and the sweeps under `DIR/domains/`) and train with their code as in the "
          "README; score their predictions with `synth eval --pred`.", ""]
    path = out / "study.md"
    path.write_text("\n".join(L), encoding="utf-8")
    return path


def conclusions(result: dict[str, Any]) -> list[str]:
    """Plain-word conclusions, each computed from ``result``."""
    out = []
    src = result["source"]
    beat = [n for n, s in src.items() if s["beats_sgbm"]]
    miss = [n for n, s in src.items() if not s["beats_sgbm"]]
    out.append(f"In-domain, {len(beat)} of {len(src)} networks beat SGBM with separated intervals"
               + (f"; not: {', '.join(miss)}." if miss else "."))
    n_pl = sum(r["plateaued"] for run in result["training"].values() for r in run.values())
    n_all = sum(len(run) for run in result["training"].values())
    out.append(f"{n_pl} of {n_all} training runs reached the plateau rule before the step cap.")
    by = {s: [o["claim"] for o in result["orderings"] if o["status"] == s] for s in ("holds", "fails", "not resolved")}
    if by["holds"]:
        out.append("Agrees with the paper: " + "; ".join(by["holds"]) + ".")
    if by["fails"]:
        out.append("Against the paper (the intervals separate the other way): " + "; ".join(by["fails"]) + ".")
    if by["not resolved"]:
        out.append(f"Not resolved with {len(result['config']['seeds'])} seeds (intervals overlap): "
                   + "; ".join(by["not resolved"]) + ".")
    best = min((r for r in result["rows"]), key=lambda r: r["epe"]["mean"])
    net = min((r for r in result["rows"] if r["method"] != "sgbm"), key=lambda r: r["epe"]["mean"])
    sgbm = min((r for r in result["rows"] if r["method"] == "sgbm"), key=lambda r: r["epe"]["mean"])
    out.append(f"Lowest mean target EPE: {best['method']} {best['train_label']} on target {best['eval_input'].upper()} "
               f"({_ci(best['epe'])} px); best network row {net['train_label']} on target {net['eval_input'].upper()} "
               f"{_ci(net['epe'])} px against SGBM's best {_ci(sgbm['epe'])} px ({sgbm['eval_input'].upper()}): the network "
               + {"lower": "is resolved better", "higher": "is resolved worse", "overlap": "is not resolved apart"}[
                   compare(MeanCI.from_dict(net["epe"]), MeanCI.from_dict(sgbm["epe"]))] + ".")
    deg = {k: MeanCI.from_dict(v["ratio"]) for k, v in result["degradation"].items() if not k.startswith("sgbm")}
    out.append("Degradation target / in-domain EPE: " + ", ".join(f"{k} {v.text()}x" for k, v in deg.items()) + ".")
    groups: dict[str, list[str]] = {}
    for name, a in result["ablation"].items():
        groups.setdefault(a["verdict"]["verdict"], []).append(a["label"])
    for v in ("neutralised", "reduced", "not neutralised", "PPN only", "harmless", "not resolved"):
        if v in groups:
            out.append(f"{VERDICT_TEXT[v][0].upper() + VERDICT_TEXT[v][1:]}: {', '.join(groups[v])}.")
    return out
