"""Every figure of the report, computed from the per-image scores a study stored (a pure function
of ``study.json``'s ``config`` and ``scores``, so ``--report-only`` recomputes it all).

Score keys: a model is ``<run>/r<k>`` (replicate k) or ``sgbm``; an evaluation set is
``in_domain`` (a network's own domain's test split, its own input), ``<domain>/<input>`` for SGBM
on a domain's test split, ``target/<input>``, ``target_scenes/<input>`` and
``ablation/<point>/<input>``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from synth.studies.domain_gap.orderings import CLAIMS, evaluate_claims
from synth.studies.domain_gap.plan import ABLATION_NETS, INPUTS, METRICS, TABLE_RUNS, TRAIN_RUNS
from synth.studies.domain_gap.statistics import (
    StatsSettings,
    compare_arms,
    grand_mean_ci,
    holm,
    paired_effect,
    variance_components,
)

#: An ablation change counts as "none" when its whole interval lies within ± this fraction of the
#: network's EPE at zero strength (an equivalence margin; a wide interval around 0 is "unresolved").
NO_EFFECT_MARGIN = 0.10


def matrix(result: dict[str, Any], run: str, key: str, metric: str = "epe") -> np.ndarray:
    """[replicates, images] of ``metric`` of ``run`` on evaluation set ``key`` (``run`` may be
    ``sgbm``: one row)."""
    scores = result["scores"]
    if run == "sgbm":
        return np.array([[r[metric] for r in scores["sgbm"][key]]])
    k = len(result["config"]["seeds"])
    return np.array([[r[metric] for r in scores[f"{run}/r{i}"][key]] for i in range(k)])


def _tests(result: dict[str, Any]) -> StatsSettings:
    return StatsSettings(**result["config"]["tests"])


def in_domain(result: dict[str, Any], t: StatsSettings) -> dict[str, Any]:
    """Each network on its own domain's test split against SGBM on the same images (EPE, bad-1,
    D1), one-sided (network better), Holm over all networks and metrics."""
    out, pvals = {}, []
    for run in result["config"]["runs"]:
        dom, inp, label = TRAIN_RUNS[run]
        row: dict[str, Any] = {"domain": dom, "input": inp, "label": label}
        for m in ("epe", "bad1", "d1"):
            net, sg = matrix(result, run, "in_domain", m), matrix(result, "sgbm", f"{dom}/{inp}", m)
            c = compare_arms(net, sg, f"in_domain:{run}:{m}", t)
            row[m] = {"net": grand_mean_ci(net, f"in_domain:{run}:{m}:net", t), "sgbm": float(sg.mean()),
                      "delta": {k: c[k] for k in ("estimate", "lo", "hi", "se", "p_less")}}
            pvals.append(c["p_less"])
        out[run] = row
    adj = iter(holm(pvals))
    for row in out.values():
        for m in ("epe", "bad1", "d1"):
            row[m]["p_holm"] = next(adj)
        row["beats_sgbm"] = all(row[m]["p_holm"] < t.alpha for m in ("epe", "bad1"))
    return out


def table(result: dict[str, Any], domain: str, t: StatsSettings) -> list[dict[str, Any]]:
    """Table 1 rows on ``domain`` (``target`` or ``target_scenes``): the three table runs on both
    inputs, then SGBM; every metric's grand mean with its crossed-bootstrap interval and the
    variance components of the EPE."""
    rows = []
    for run in TABLE_RUNS:
        for inp in INPUTS:
            key = f"{domain}/{inp}"
            rows.append({"run": run, "label": TRAIN_RUNS[run][2], "input": inp,
                         **{m: grand_mean_ci(matrix(result, run, key, m), f"{key}:{run}:{m}", t) for m in METRICS},
                         "components": variance_components(matrix(result, run, key))})
    for inp in INPUTS:
        key = f"{domain}/{inp}"
        rows.append({"run": "sgbm", "label": f"SGBM ({inp.upper()} input)", "input": inp,
                     **{m: {"estimate": float(matrix(result, "sgbm", key, m).mean()), "se": 0.0,
                            "lo": float(matrix(result, "sgbm", key, m).mean()),
                            "hi": float(matrix(result, "sgbm", key, m).mean())} for m in METRICS}})
    return rows


def orderings(result: dict[str, Any], domain: str, t: StatsSettings) -> list[dict[str, Any]]:
    rows = {(run, inp): matrix(result, run, f"{domain}/{inp}") for run in TABLE_RUNS for inp in INPUTS}
    return evaluate_claims(rows, t, CLAIMS)


def shifts(result: dict[str, Any], t: StatsSettings) -> dict[str, Any]:
    """Per table run on its own input: EPE in-domain, on the target's scenes (source camera) and on
    the target, and the device shift target - target scenes (same networks, same scenes: paired)."""
    out = {}
    for run in TABLE_RUNS:
        inp = TRAIN_RUNS[run][1]
        ind, ts, tg = (matrix(result, run, k) for k in ("in_domain", f"target_scenes/{inp}", f"target/{inp}"))
        dev = compare_arms(tg, ts, f"device_shift:{run}", t, paired=True)
        out[run] = {"input": inp, "in_domain": float(ind.mean()), "target_scenes": float(ts.mean()),
                    "target": float(tg.mean()), "scene_ratio": float(ts.mean() / ind.mean()),
                    "target_ratio": float(tg.mean() / ind.mean()),
                    "device_shift": {k: dev[k] for k in ("estimate", "lo", "hi", "se", "p_less", "p_greater")}}
    return out


def effect(d: dict[str, float], margin_px: float, alpha: float) -> str:
    """``none`` (interval within ± margin), ``raises`` (harm resolved), ``lowers`` (help
    resolved) or ``unresolved``."""
    if -margin_px <= d["lo"] and d["hi"] <= margin_px:
        return "none"
    if d["p_harm"] < alpha:
        return "raises"
    if d["p_help"] < alpha:
        return "lowers"
    return "unresolved"


VERDICTS = ("neutralised", "reduced", "not neutralised", "PPN only", "harmless", "not resolved")


def factor_verdict(points: list[dict[str, Any]], alpha: float, margin: float = NO_EFFECT_MARGIN) -> dict[str, Any]:
    """Whether PPN neutralises a factor, from the paired changes of the RGB- and PPN-trained
    networks at the strongest level: ``neutralised`` (RGB-trained rises, PPN-trained within the
    margin or falling), ``reduced`` (both rise, PPN's rise resolved smaller), ``not neutralised``
    (both rise), ``PPN only``, ``harmless`` (neither rises), ``not resolved``."""
    last = points[-1]
    m = {lab: margin * points[0][lab]["epe"]["estimate"] for lab in ABLATION_NETS}
    e = {lab: effect(last[lab]["delta"], m[lab], alpha) for lab in ABLATION_NETS}
    er, ep = e["RGB-trained"], e["PPN-trained"]
    calm = ("none", "lowers")
    if er == "raises" and ep in calm:
        v = "neutralised"
    elif er == "raises" and ep == "raises":
        v = "reduced" if last["ppn_minus_rgb_rise"]["hi"] < 0 else "not neutralised"
    elif ep == "raises" and er in calm:
        v = "PPN only"
    elif er in calm and ep in calm:
        v = "harmless"
    else:
        v = "not resolved"
    return {"verdict": v, "rgb_effect": er, "ppn_effect": ep, "margin_px": m}


def ablation(result: dict[str, Any], t: StatsSettings) -> dict[str, Any]:
    """Per factor and strength: each ablation network's EPE and its paired change against the
    zero strength (crossed bootstrap of the difference), the PPN-minus-RGB difference of the
    rises, SGBM's change, the measured strength and the noise budget; the verdict."""
    out = {}
    for name, pts in result["ablation_points"].items():
        zero = pts[0]["point"]
        rows = []
        for p in pts:
            row = {k: p[k] for k in p if k not in ("settings",)}
            rises = {}
            for lab, (run, inp) in ABLATION_NETS.items():
                key, key0 = f"ablation/{p['point']}/{inp}", f"ablation/{zero}/{inp}"
                e, e0 = matrix(result, run, key), matrix(result, run, key0)
                row[lab] = {"epe": grand_mean_ci(e, f"{key}:{run}", t),
                            "delta": paired_effect(e0, e, f"{key}-{key0}:{run}", t)}
                rises[lab] = e - e0
            row["ppn_minus_rgb_rise"] = grand_mean_ci(rises["PPN-trained"] - rises["RGB-trained"],
                                                      f"rise:{name}:{p['point']}", t) if p is not pts[0] else None
            for inp in INPUTS:
                row[f"SGBM {inp.upper()}"] = float(matrix(result, "sgbm", f"ablation/{p['point']}/{inp}").mean())
            rows.append(row)
        verdict = factor_verdict(rows, t.alpha) if len(rows) > 1 else None
        out[name] = {"points": rows, "verdict": verdict}
    return out


def positive_control(result: dict[str, Any], abl: dict[str, Any], t: StatsSettings) -> dict[str, Any]:
    """The control factor at its strength: each ablation network's paired change and whether its
    harm is resolved (one-sided, level α)."""
    name, strength = result["config"]["positive_control"]
    row = next(p for p in abl[name]["points"] if p["strength"] == strength)
    nets = {lab: {k: row[lab]["delta"][k] for k in ("estimate", "lo", "hi", "p_harm", "mde")} for lab in ABLATION_NETS}
    return {"factor": name, "strength": strength, "nets": nets,
            "resolved": all(v["p_harm"] < t.alpha for v in nets.values())}


def analyse(result: dict[str, Any]) -> dict[str, Any]:
    """All of the above; plus the bars of the study's quick mode."""
    t = _tests(result)
    ind = in_domain(result, t)
    tgt = orderings(result, "target", t)
    abl = ablation(result, t)
    pc = positive_control(result, abl, t)
    out = {"in_domain": ind, "target_table": table(result, "target", t),
           "target_scenes_table": table(result, "target_scenes", t), "orderings": tgt,
           "orderings_target_scenes": orderings(result, "target_scenes", t), "shifts": shifts(result, t),
           "ablation": abl, "positive_control": pc}
    out["bars"] = {"positive_control_resolved": pc["resolved"],
                   "every_network_beats_sgbm_in_domain": all(r["beats_sgbm"] for r in ind.values()),
                   "orderings_classified": all(o["status"] in ("holds", "fails", "not resolved") and o["comparison"]["mde"] > 0
                                               for o in tgt)}
    return out
