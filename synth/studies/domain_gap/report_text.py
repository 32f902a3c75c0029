"""The report's prose sections: the set-up (domains, inputs, reproducibility, time and load), the
plain-word conclusions and the modes' cost; each computed from the result dict."""

from __future__ import annotations

import math

import json
from typing import Any

from synth.io.text import yaml_safe_load
from synth.studies.domain_gap.factors import FACTORS
from synth.studies.domain_gap.plan import STUDY_MODES, TRAIN_RUNS
from synth.studies.domain_gap.statistics import ci_text, fmt_p


def _settings(d: dict[str, Any]) -> str:
    return ", ".join(f"`{k}={json.dumps(v, allow_nan=False)}`" for k, v in d.items()) or "none"


def setup_section(result: dict[str, Any]) -> list[str]:
    cfg, env, ld, t = result["config"], result["environment"], result["load"], result["timings"]["wall_s"]
    nom = result["nominal_camera"]
    n_rep = len(cfg["seeds"])
    L = ["# Domain-gap study", "",
         f"Render config `{cfg['generate_config']}`" + (f" + {', '.join(cfg['generate_overrides'])}" if cfg["generate_overrides"] else "")
         + f": {nom['width_px']}x{nom['height_px']} px (fx {nom['fx_px']:.1f} px). {n_rep} replicates per run (seeds "
         f"{list(cfg['seeds'])}, each on its own {100 * cfg['train_fraction']:g} % subset of its training split), "
         f"{cfg['steps']} training steps each. Every figure below is the grand mean over replicates and evaluation "
         "images with a 95 % crossed-bootstrap interval (replicates and scenes resampled), and every ordering a "
         "one-sided test; all of them are recomputed by `synth study --report-only` from the per-image scores in "
         "study.json.", "",
         f"Wall time of this invocation {t['total'] / 60:.1f} min on {ld['cores']} cores ({env['device']}; "
         f"{sum(r.get('rendered_now', 0) for r in result['renders'].values())} of "
         f"{sum(r.get('num_samples', 0) for r in result['renders'].values() if 'same_as' not in r)} samples rendered in it: "
         "a resumed run skips completed work): "
         + ", ".join(f"{k} {v:.0f} s" for k, v in t.items() if k != "total")
         + f". 1-minute load average during the run: mean {ld['loadavg_1min_mean']:.2f}, max {ld['loadavg_1min_max']:.2f} "
         f"(at the start {ld['loadavg_at_start'][0]:.2f}); the study itself used {ld['study_cores_used_mean']:.2f} cores "
         f"on average, so other work on the machine added about {ld['other_load_estimate']:.2f}.", "",
         f"Reproducibility: torch {env['torch']}, {env['threads']} torch thread(s) per process in every training and "
         f"scoring job, `torch.use_deterministic_algorithms({env['deterministic']})`, {env['workers']} worker "
         "process(es); the data order of each run depends on its seed only, results are keyed by run. Two runs with "
         "the same settings give the same study.json apart from the timing and load fields. Content digests of every "
         "dataset are in study.json (`datasets`).", "",
         "## Domains", "",
         "| domain | what | scenes | settings |", "|---|---|---|---|"]
    rs = result["renders"]
    L.append(f"| speckle (source) | the source sampler, nominal camera and projector | {rs['source']['num_samples']} | "
             f"`{cfg['generate_config']}` |")
    L.append(f"| textured (SceneFlow analogue) | its own renders: another layout and depth range, texture on every "
             f"surface; developed with the projector off | {rs['sceneflow']['num_samples']} | "
             f"{_settings(cfg['sceneflow_scene'])}; {_settings(cfg['sceneflow_develop'])} |")
    L.append(f"| target scenes, source camera | the cross-scene sampler through the nominal devices | "
             f"{rs['target_scenes']['num_samples']} | {_settings(cfg['target_scene'])} |")
    L.append(f"| target | the same scenes through the target's devices | {rs['target_scenes']['num_samples']} | "
             + ", ".join(f"{FACTORS[n].label} {s:g} {FACTORS[n].unit}" for n, s in cfg["target_factors"].items())
             + (f"; measured: {', '.join(f'{k} {v:.2f}' for k, v in result['target_measured'].items())}"
                if result["target_measured"] else "") + " |")
    L += ["", f"Inputs: both arms see the same developed 8-bit camera output (`ppn.source` "
          f"`{_ppn_setting(result, 'source')}`): RGB networks `im*.png`, PPN networks `ppn*.png` decoded from it with "
          f"the encoding `{_ppn_setting(result, 'encoding')}` (cos φ, sin φ and the fringe visibility M / mean, in "
          "which the albedo cancels). " + "; ".join(f"{run}: {TRAIN_RUNS[run][0]} / {TRAIN_RUNS[run][1].upper()}"
                                                  for run in cfg["runs"]) + ".", "",
          "Render noise against the camera's noise (render / sensor RMS, image / PPN phase, over lit, non-occluded "
          "pixels of the first scenes; it must stay below 0.5):", ""]
    def ratio(x: float | None) -> float:  # a ratio with no pixels to measure (null in study.json) ranks last
        return -math.inf if x is None else float(x)

    def shown(x: float | None) -> str:
        return "n/a (no pixels)" if x is None else f"{x:.2f}"

    for dom, pts in result["noise_budget"].items():
        worst = max(pts.items(), key=lambda kv: max(ratio(kv[1]["image_ratio"]), ratio(kv[1]["phase_ratio"])))
        L.append(f"- {dom}: {len(pts)} setting(s), worst {worst[0]} {shown(worst[1]['image_ratio'])} / "
                 f"{shown(worst[1]['phase_ratio'])} ({'ok' if all(p['ok'] for p in pts.values()) else 'ABOVE 0.5'})")
    L.append("")
    return L


def _ppn_setting(result: dict[str, Any], key: str) -> str:

    from synth.studies.domain_gap.data import resolve_config

    conf = yaml_safe_load(resolve_config(result["config"]["generate_config"]).read_text(encoding="utf-8"))
    defaults = {"source": "isp_linear", "encoding": "cos_sin_mod"}
    return str((conf.get("ppn") or {}).get(key, defaults[key]))


def conclusions(result: dict[str, Any], verdict_text: dict[str, str], verdicts: tuple[str, ...]) -> list[str]:
    """Plain-word conclusions, each computed from ``result``."""
    a = result["analysis"]
    out = []
    ind = a["in_domain"]
    miss = [r for r, v in ind.items() if not v["beats_sgbm"]]
    out.append(f"In-domain, {len(ind) - len(miss)} of {len(ind)} networks beat SGBM on EPE and bad-1 (resolved)"
               + (f"; not: {', '.join(miss)}." if miss else "."))
    pc = a["positive_control"]
    out.append(f"The positive control ({FACTORS[pc['factor']].label} {pc['strength']:g}) is "
               + ("resolved as harmful for both networks: the design can detect an effect of that size."
                  if pc["resolved"] else "NOT resolved: the design cannot detect even that effect."))
    by = {s: [o for o in a["orderings"] if o["status"] == s] for s in ("holds", "fails", "not resolved")}
    if by["holds"]:
        out.append("Holds (agrees with the paper): " + "; ".join(f"{o['claim']} (Δ {ci_text(o['comparison'])} px, "
                                                               f"p_holm {fmt_p(o['p_holm'])})" for o in by["holds"]) + ".")
    if by["fails"]:
        out.append("Fails (resolved against the paper): " + "; ".join(
            f"{o['claim']} (Δ {ci_text(o['comparison'])} px, reverse p_holm {fmt_p(o['p_reverse_holm'])})" for o in by["fails"]) + ".")
    if by["not resolved"]:
        out.append("Not resolved: " + "; ".join(
            f"{o['claim']} (Δ {ci_text(o['comparison'])} px, MDE {o['comparison']['mde']:.3f} px; the observed Δ would "
            f"need {o['comparison']['design']['replicates'] or 'no number of'} replicates or "
            f"{o['comparison']['design']['images'] or 'no number of'} scenes)" for o in by["not resolved"]) + ".")
    lean = [o["claim"] for o in by["not resolved"] if (o["comparison"]["estimate"] > 0) != (o["kind"] == "worst")]
    if lean:
        out.append("Unresolved but leaning against the paper (the observed difference has the other sign): "
                   + "; ".join(lean) + ".")
    for run, s in a["shifts"].items():
        d = s["device_shift"]
        out.append(f"{run}: in-domain {s['in_domain']:.2f} px, target scenes with the source camera "
                   f"{s['target_scenes']:.2f} px, target {s['target']:.2f} px; the device shift alone adds "
                   f"{ci_text(d)} px (p {fmt_p(d['p_greater'])}).")
    groups: dict[str, list[str]] = {}
    for name, ab in a["ablation"].items():
        groups.setdefault(ab["verdict"]["verdict"], []).append(FACTORS[name].label)
    for v in verdicts:
        if v in groups:
            out.append(f"{verdict_text[v][0].upper() + verdict_text[v][1:]}: {', '.join(groups[v])}.")
    bad = [f"{d}/{p}" for d, pts in result["noise_budget"].items() for p, v in pts.items() if not v["ok"]]
    out.append("Render noise stays below half the sensor noise at every setting measured." if not bad else
               "Render noise is above half the sensor noise at: " + ", ".join(bad) + " (raise the render's spp).")
    return out


def cost_section(result: dict[str, Any]) -> list[str]:
    """The modes and their cost: this run's per-unit costs, and what the others need."""
    t, cpu = result["timings"]["wall_s"], result["timings"]["cpu_s"]
    cfg = result["config"]
    n_runs = len(result["training"])
    steps = sum(r["steps"] for r in result["training"].values())
    train_cpu = sum(r.get("train_seconds", 0.0) for r in result["training"].values())
    rendered = sum(r.get("num_samples", 0) for r in result["renders"].values() if "same_as" not in r)
    per_step = train_cpu / max(steps, 1)
    L = ["## Modes and cost", "",
         f"This run: {rendered} samples rendered ({cpu.get('render', 0):.0f} CPU-s), {n_runs} runs x {cfg['steps']} steps "
         f"({per_step:.3f} s per step per process, {cfg['train']['crop_hw'][0]}x{cfg['train']['crop_hw'][1]} crops, batch "
         f"{cfg['train']['batch']}), scoring {cpu.get('scoring', 0):.0f} CPU-s.", ""]
    for mode in ("quick", "gpu", "full"):
        m = STUDY_MODES[mode]
        runs = len(m.runs) * len(m.seeds)
        crop = m.train["crop_hw"]
        ratio = crop[0] * crop[1] * m.train["batch"] / (cfg["train"]["crop_hw"][0] * cfg["train"]["crop_hw"][1]
                                                        * cfg["train"]["batch"])
        width = (m.train.get("model_kwargs", {}).get("channels", 32) / 32) ** 2
        cpu_h = runs * m.steps * per_step * ratio * width / 3600
        L.append(f"- `synth study --mode {mode}`: {m.num_source} source / {m.num_sceneflow} SceneFlow-analogue / "
                 f"{m.num_target} target scenes, {len(m.seeds)} replicates, {runs} runs x {m.steps} steps at "
                 f"{crop[0]}x{crop[1]} x {m.train['batch']}: about {cpu_h:.1f} CPU-hours of training on this machine's "
                 "cores (linear in crop area x batch x width², from this run's per-step cost)"
                 + {"quick": f"; measured here: {t['total'] / 60:.1f} min wall.",
                    "gpu": "; sized for one GPU in <= 15 min (renders on the CUDA Mitsuba variant, training and scoring on "
                           "the GPU): not run, no GPU figure is claimed.",
                    "full": "; the paper's scale, for a GPU node or cluster: not run."}[mode])
    L += ["", "For IGEV / RAFT-Stereo-scale networks, export the study's domains (`synth export DIR/renders/source "
          "--layout sceneflow --image ppn`, and the sweeps under `DIR/domains/`) and score their predictions with "
          "`synth eval --pred`.", ""]
    return L
