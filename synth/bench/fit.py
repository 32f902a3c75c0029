"""The ``fit`` section of ``make bench``: the round trip of ``synth fit`` over several seeds.

For each seed, ``synth fit simulate --seed S`` draws a "true" rig and renders the protocol, and
``synth fit`` fits it (the closure on the first seed only); both run as subprocesses so that their
wall time is what a user sees. The rows give, per fitted parameter, the worst and the median
round-trip error over the seeds against the target of issue 23, and the time of simulate + fit
with what dominates it.

``python -m synth.bench.fit --seeds 5 --out DIR [--config C]`` runs it alone and writes
``DIR/fit_round_trip.{md,json}``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from synth.bench import Row, markdown_table
from synth.io.text import write_json


def _run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "synth.cli", *cmd], capture_output=True, text=True,
                       env={**os.environ})
    if r.returncode != 0:
        raise RuntimeError(f"synth {' '.join(cmd)} failed:\n{r.stderr[-3000:]}")
    return time.perf_counter() - t0


def round_trip(tmp: Path, seeds: list[int], config: str | None, closure_seeds: int = 1,
               overrides: list[str] = ()) -> dict[str, Any]:
    """Simulate and fit each seed; per-seed round trips, timings and the first seed's closure."""
    base = ["--config", config] if config else []
    for o in overrides:
        base += ["--set", o]
    per_seed = []
    for i, seed in enumerate(seeds):
        sim, fit = tmp / f"sim_{seed}", tmp / f"fit_{seed}"
        t_sim = _run(["fit", "simulate", "--seed", str(seed), "--out", str(sim), "--quiet", *base])
        args = ["fit", str(sim), "--out", str(fit), "--quiet", *base]
        if i >= closure_seeds:
            args.append("--no-closure")
        t_fit = _run(args)
        data = json.loads((fit / "fit.json").read_text())
        sim_info = json.loads((sim / "simulate.json").read_text())
        per_seed.append({"seed": seed, "simulate_s": t_sim, "fit_s": t_fit, "round_trip": data["round_trip"],
                         "closure": {k: v["residuals"] for k, v in (data.get("closure") or {}).items()
                                     if not k.startswith("_")},
                         "closure_s": (data.get("closure") or {}).get("_cost", {}).get("total_s"),
                         "simulate_stages_s": sim_info["timing_s"], "renders": sim_info["renders"],
                         "fit_blocks_s": data["timing_s"]})
    return {"seeds": per_seed, "config": config or "<defaults>"}


def summary_rows(res: dict[str, Any]) -> list[Row]:
    import numpy as np

    from synth.fit.parameters import FIT_PARAMETERS

    seeds = res["seeds"]
    rows: list[Row] = []
    for key, p in FIT_PARAMETERS.items():
        errs = [s["round_trip"].get(key) for s in seeds]
        errs = [e for e in errs if e is not None]
        if not errs:
            continue
        fitted = [e["error"] for e in errs if e["fitted"]]
        missing = [s["seed"] for s in seeds if key in s["round_trip"] and not s["round_trip"][key]["fitted"]]
        scale, unit = (100.0, "%") if p.error_kind != "absolute" else (1.0, p.unit or "")
        note = f"{len(fitted)}/{len(errs)} seeds fitted" + (f" (not fitted at seeds {missing})" if missing else "")
        met = None if p.target is None or not fitted else all(e <= p.target for e in fitted)
        rows.append({"name": f"fit round trip: {key} worst", "value": scale * max(fitted) if fitted else float("nan"),
                     "unit": unit, "target": p.target_text, "note": note + ("" if met is None else
                                                                            f"; target {'met' if met and not missing else 'NOT met'}")})
        rows.append({"name": f"fit round trip: {key} median", "value": scale * float(np.median(fitted)) if fitted
                     else float("nan"), "unit": unit, "note": ""})
    t_sim = [s["simulate_s"] for s in seeds]
    t_fit = [s["fit_s"] for s in seeds if s["closure_s"] is not None]
    st = seeds[0]["simulate_stages_s"]
    rows.append({"name": "fit: synth fit simulate, wall", "value": float(np.median(t_sim)), "unit": "s",
                 "note": f"median of {len(t_sim)}; first seed: render {st['render_s']:.0f} s ({seeds[0]['renders']} "
                         f"renders), optics {st['optics_s']:.0f} s, sensor+ISP {st['sensor_isp_s']:.0f} s"})
    if t_fit:
        s0 = seeds[0]
        blocks = ", ".join(f"{k} {v:.0f} s" for k, v in s0["fit_blocks_s"].items())
        rows.append({"name": "fit: synth fit with closure, wall", "value": float(np.median(t_fit)), "unit": "s",
                     "note": f"fit {blocks}"})
        rows.append({"name": "fit: simulate + fit (with closure), wall", "value": float(np.median(t_sim)) +
                     float(np.median(t_fit)), "unit": "s", "target": "<= 600 s on 2 cores", "note": ""})
    for name, res_ in seeds[0]["closure"].items():
        for k, v in res_.items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                rows.append({"name": f"fit closure (seed {seeds[0]['seed']}): {name} {k}", "value": v, "unit": "",
                             "note": ""})
    return rows


def to_markdown(rows: list[Row], note: str) -> str:
    return markdown_table("synth fit round trip", note, rows)


def main(argv: list[str] | None = None) -> int:
    import platform

    ap = argparse.ArgumentParser(prog="python -m synth.bench.fit", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], dest="overrides")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    work = args.out / "work"
    work.mkdir(exist_ok=True)
    res = round_trip(work, list(range(args.first_seed, args.first_seed + args.seeds)), args.config,
                     overrides=args.overrides)
    rows = summary_rows(res)
    write_json(args.out / "fit_round_trip.json", {"rows": rows, **res})
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    note = (f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}; load average at "
            f"the end {load}; config {res['config']}, seeds {[s['seed'] for s in res['seeds']]}.")
    (args.out / "fit_round_trip.md").write_text(to_markdown(rows, note))
    print((args.out / "fit_round_trip.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
