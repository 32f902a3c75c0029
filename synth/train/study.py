"""The domain-gap study (``synth study``): the structure of the paper's Table 1 on synthetic data.

Domains (all from stored linear passes, so one render serves several domains):

``textured``        the SceneFlow analogue: the *source* scenes (textures on) re-developed with
                    the projector off (``projector.gain = 0``) and the ambient raised
                    (``ambient.level``, default 10, about the projector's share of the signal)
``speckle``         the source scenes as rendered: RGB phase speckle on
``target``          unseen scenes (another dataset seed), speckle on, re-developed with shifted
                    camera settings (default: ambient ×3, crosstalk 0.05, bilinear demosaic,
                    WB/CCM for the ambient illuminant instead of the projector)

Networks (:data:`TRAIN_RUNS`, the small baseline of :mod:`synth.train.models` unless the study
config names another model): ``textured`` on RGB (SceneFlow), ``textured`` on PPN
(SceneFlow+PPN), ``speckle`` on PPN (Speckle+PPN); plus ``speckle`` on RGB for the robustness
curves' RGB network. Each is validated on the target's RGB and PPN images -> the 6 rows of
Table 1; SGBM (no training) gives one row per target input.

Degradation ratio of a model = EPE on the target with its own input type / EPE on the held-out
(val + test) samples of its own source domain.

Robustness curves: EPE on the target scenes (nominal camera) against ``ambient.level`` and
against ``sensor.crosstalk``, RGB vs PPN input, for SGBM and the speckle-trained networks;
drawn as PNGs with OpenCV (no matplotlib needed).

Output folder::

    source/  target_scenes/           generated datasets (``synth generate``)
    domains/textured/  domains/target/  curves/ambient/  curves/crosstalk/   sweeps
    runs/<name>/                      training runs (``synth train`` layout)
    study.json  table.txt  curve_ambient.png  curve_crosstalk.png
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from synth.errors import ConfigError

RENDER_CONFIGS = Path(__file__).resolve().parents[2] / "render_configs"

#: Training runs: name -> (source domain, input, label in the table).
TRAIN_RUNS: dict[str, tuple[str, str, str]] = {
    "textured_rgb": ("textured", "rgb", "textured (SceneFlow)"),
    "textured_ppn": ("textured", "ppn", "textured+PPN (SceneFlow+PPN)"),
    "speckle_ppn": ("speckle", "ppn", "speckle+PPN"),
    "speckle_rgb": ("speckle", "rgb", "speckle (RGB; curves only)"),
}
TABLE_RUNS = ("textured_rgb", "textured_ppn", "speckle_ppn")
INPUTS = ("rgb", "ppn")


@dataclass(frozen=True)
class StudyConfig:
    """The study's settings (presets: :data:`STUDY_MODES`).

    Attributes
    ----------
    generate_config
        ``synth generate`` YAML for both datasets (relative paths: to ``render_configs/``).
    generate_overrides
        Extra ``--set KEY=VALUE`` for both datasets.
    num_source, num_target, source_seed, target_seed
        Samples and dataset seeds (different seeds: unseen target scenes).
    textured, target_shift
        Sweep parameters (``synth sweep`` keys) of the textured source domain and of the target.
    ambient_levels, crosstalks
        x values of the robustness curves (on the target scenes, nominal camera otherwise).
    train
        :class:`~synth.train.loop.TrainConfig` fields shared by every run (crop_hw, batch,
        steps, lr, model, ...).
    runs
        Which of :data:`TRAIN_RUNS` to train (the three table runs are required).
    masks
        Masks of training and scoring.
    workers
        ``synth generate`` / ``synth sweep`` processes.
    """

    generate_config: str = "study_quick.yaml"
    generate_overrides: tuple[str, ...] = ()
    num_source: int = 24
    num_target: int = 8
    source_seed: int = 100
    target_seed: int = 200
    textured: dict[str, Any] = field(default_factory=lambda: {"projector.gain": 0.0, "ambient.level": 10.0})
    target_shift: dict[str, Any] = field(default_factory=lambda: {
        "ambient.level": 3.0, "sensor.crosstalk": 0.05, "isp.demosaic": "bilinear", "camera.wb_illuminant": "ambient"})
    ambient_levels: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0, 8.0)
    crosstalks: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)
    train: dict[str, Any] = field(default_factory=lambda: {
        "crop_hw": (64, 128), "batch": 4, "steps": 300, "lr": 1e-3, "ckpt_every": 50})
    runs: tuple[str, ...] = ("textured_rgb", "textured_ppn", "speckle_ppn", "speckle_rgb")
    masks: str = "nocc+lit"
    workers: int | None = None

    def __post_init__(self) -> None:
        for r in self.runs:
            if r not in TRAIN_RUNS:
                raise ConfigError(f"study.runs: unknown run {r!r} (choose from {', '.join(TRAIN_RUNS)})")
        missing = [r for r in TABLE_RUNS if r not in self.runs]
        if missing:
            raise ConfigError(f"study.runs: the table needs {missing}")
        if self.num_source < 5 or self.num_target < 1:
            raise ConfigError(f"study: num_source must be >= 5 (train and val), num_target >= 1; got "
                              f"{self.num_source}, {self.num_target}")
        if self.source_seed == self.target_seed:
            raise ConfigError("study: target_seed must differ from source_seed (unseen scenes)")


#: Presets of ``synth study --mode``. quick: this CPU machine, < 20 min; full: a GPU.
STUDY_MODES: dict[str, StudyConfig] = {
    "quick": StudyConfig(),
    "full": StudyConfig(
        generate_config="study_full.yaml", num_source=2000, num_target=200,
        ambient_levels=(0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0), crosstalks=(0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3),
        train={"crop_hw": (256, 512), "batch": 8, "steps": 50000, "lr": 2e-4, "ckpt_every": 1000,
               "val_every": 5000, "val_max_samples": 50},
    ),
}


# --------------------------------------------------------------------------------------------
# Datasets
# --------------------------------------------------------------------------------------------


def _resolve_config(path: str) -> Path:
    p = Path(path)
    if not p.is_file() and (RENDER_CONFIGS / p).is_file():
        p = RENDER_CONFIGS / p
    if not p.is_file():
        raise ConfigError(f"study.generate_config: no file {path!r} (nor in {RENDER_CONFIGS})")
    return p


def generate(cfg: StudyConfig, out: Path, num: int, seed: int, progress: bool) -> Path:
    """``synth generate`` (resumed when ``out`` holds a partial dataset)."""
    from synth.cli import main

    if (out / "manifest.json").is_file():
        m = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
        if m.get("num_samples", 0) >= num:
            return out
    argv = ["generate", "--config", str(_resolve_config(cfg.generate_config)), "--num", str(num), "--out", str(out),
            "--seed", str(seed)]
    for o in cfg.generate_overrides:
        argv += ["--set", o]
    if cfg.workers is not None:
        argv += ["--workers", str(cfg.workers)]
    if out.exists():
        argv.append("--resume")
    if not progress:
        argv.append("--no-progress")
    rc = main(argv)
    if rc != 0:
        raise ConfigError(f"study: synth generate into {out} failed (exit code {rc})")
    return out


def sweep(source: Path, out: Path, axes: dict[str, Sequence[Any]], workers: int | None, progress: bool) -> list[Path]:
    """``synth sweep`` of ``source`` over the grid ``axes`` -> the variant roots, in grid order."""
    from synth.dataset.sweep import SWEEP_JSON, SweepAxis, make_plan, sweep_dataset

    plan = make_plan([SweepAxis(k, tuple(v)) for k, v in axes.items()])
    sweep_dataset(source, out, plan, resume=(out / SWEEP_JSON).is_file(), workers=workers or 1, progress=progress)
    record = json.loads((out / SWEEP_JSON).read_text(encoding="utf-8"))
    return [out / v["name"] for v in record["variants"]]


def all_folders(root: Path) -> list[Path]:
    from synth.train.samples import SPLIT_NAMES, read_split

    return sorted(f for s in SPLIT_NAMES for f in read_split(root, s))


def heldout_folders(root: Path) -> list[Path]:
    from synth.train.samples import read_split

    return sorted(read_split(root, "val") + read_split(root, "test"))


# --------------------------------------------------------------------------------------------
# Scoring
# --------------------------------------------------------------------------------------------


def score(predict: Callable[[Path], np.ndarray], folders: Sequence[Path], masks: str) -> dict[str, float]:
    """:class:`~synth.train.metrics.MetricAccumulator` result of ``predict`` over ``folders``."""
    from synth.train.metrics import MetricAccumulator
    from synth.train.samples import load_ground_truth, parse_masks

    if not folders:
        raise ConfigError("study: nothing to score (no samples)")
    acc = MetricAccumulator()
    for f in folders:
        gt = load_ground_truth(f, 0, parse_masks(masks))
        acc.add(predict(f), gt.disparity_px, gt.valid)
    return acc.result()


def _predictors(models: dict[str, Any]) -> dict[str, Callable[[str], Callable[[Path], np.ndarray]]]:
    """method name -> (input mode -> predictor): ``sgbm`` and every trained run."""
    from synth.train.evaluate import sgbm_predictor
    from synth.train.loop import network_predictor

    out: dict[str, Callable[[str], Callable[[Path], np.ndarray]]] = {"sgbm": lambda inp: sgbm_predictor(inp, fill=True)}
    for name, model in models.items():
        out[name] = lambda inp, m=model: network_predictor(m, inp)
    return out


def degradation_ratios(rows: Sequence[dict[str, Any]], source_epe: dict[str, float]) -> dict[str, dict[str, float]]:
    """Per method trained on (or, for SGBM, run on) one input type: target EPE / source EPE.

    ``source_epe``: key ``"<run>"`` (a network on its own held-out source samples) or
    ``"sgbm_<input>"`` (SGBM on the held-out speckle source samples)."""
    out = {}
    for r in rows:
        own = r["method"] == "sgbm" or r["eval_input"] == TRAIN_RUNS[r["run"]][1]
        if not own:
            continue
        key = f"sgbm_{r['eval_input']}" if r["method"] == "sgbm" else r["run"]
        src = source_epe[key]
        out[key] = {"target_epe": r["epe"], "source_epe": src,
                    "ratio": r["epe"] / src if src > 0 else float("nan")}
    return out


def check_orderings(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The paper's claims (§4.3) as comparisons of target EPE (lower is better)."""
    e = {(r["run"], r["eval_input"]): r["epe"] for r in rows if r["method"] != "sgbm"}
    claims = [
        ("Speckle+PPN on target PPN is the best of the six", ("speckle_ppn", "ppn"),
         min((k for k in e if k != ("speckle_ppn", "ppn")), key=lambda k: e[k])),
        ("SceneFlow+PPN beats SceneFlow (each on its own input)", ("textured_ppn", "ppn"), ("textured_rgb", "rgb")),
        ("SceneFlow+PPN does better on target PPN than on target RGB", ("textured_ppn", "ppn"), ("textured_ppn", "rgb")),
        ("Speckle+PPN on target RGB beats SceneFlow on target RGB", ("speckle_ppn", "rgb"), ("textured_rgb", "rgb")),
        ("SceneFlow (RGB) fails worst on target PPN", ("textured_rgb", "ppn"),
         max((k for k in e if k != ("textured_rgb", "ppn")), key=lambda k: e[k])),
    ]
    out = []
    for i, (text, a, b) in enumerate(claims):
        worst = i == len(claims) - 1  # "fails worst": a must be the largest
        holds = e[a] > e[b] if worst else e[a] < e[b]
        out.append({"claim": text, "holds": bool(holds), "a": "/".join(a), "epe_a": e[a], "b": "/".join(b),
                    "epe_b": e[b], "ratio_a_over_b": e[a] / e[b] if e[b] > 0 else float("nan")})
    return out


def format_table(result: dict[str, Any]) -> str:
    """Table 1 layout: one row per (training domain, target input), SGBM below."""
    head = f"{'method':<7}{'trained on':<30}{'validated on':<14}{'EPE px':>9}{'D1 %':>9}{'bad-1 %':>9}"
    lines = [head, "-" * len(head)]
    for r in result["rows"]:
        lines.append(f"{r['method']:<7}{r['train_label']:<30}{'target ' + r['eval_input'].upper():<14}"
                     f"{r['epe']:>9.3f}{r['d1']:>9.2f}{r['bad1']:>9.2f}")
    lines.append("")
    lines.append("cross-domain degradation (target EPE / held-out source EPE, own input type):")
    for k, v in result["degradation"].items():
        lines.append(f"  {k:<14} {v['target_epe']:7.3f} / {v['source_epe']:7.3f} = {v['ratio']:6.2f}x")
    lines.append("")
    lines.append("paper's orderings (target EPE):")
    for o in result["orderings"]:
        mark = "holds " if o["holds"] else "FAILS "
        lines.append(f"  {mark} {o['claim']}: {o['a']} {o['epe_a']:.3f} vs {o['b']} {o['epe_b']:.3f} px "
                     f"(x{o['ratio_a_over_b']:.2f})")
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# Plots (OpenCV only)
# --------------------------------------------------------------------------------------------

_COLOURS_BGR = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140)]


def line_plot_png(path: str | Path, x: Sequence[float], series: dict[str, Sequence[float]], xlabel: str,
                  ylabel: str, title: str, size_wh: tuple[int, int] = (720, 480)) -> Path:
    """A line plot (markers, axes, ticks, legend) drawn with OpenCV primitives; non-finite y
    values are left out. Dashed lines for series whose label contains ``PPN``."""
    import cv2

    w, h = size_wh
    img = np.full((h, w, 3), 255, np.uint8)
    l, r, t, b = 70, 20, 40, 55
    xs = np.asarray(x, dtype=float)
    ys = np.concatenate([np.asarray(v, dtype=float) for v in series.values()]) if series else np.zeros(1)
    ys = ys[np.isfinite(ys)]
    x0, x1 = float(xs.min()), float(xs.max()) if xs.max() > xs.min() else float(xs.min()) + 1
    y0, y1 = 0.0, float(ys.max()) * 1.1 if ys.size and ys.max() > 0 else 1.0
    px = lambda v: int(round(l + (v - x0) / (x1 - x0) * (w - l - r)))
    py = lambda v: int(round(h - b - (v - y0) / (y1 - y0) * (h - t - b)))
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.rectangle(img, (l, t), (w - r, h - b), (0, 0, 0), 1)
    for v in xs:
        cv2.line(img, (px(v), h - b), (px(v), h - b + 5), (0, 0, 0), 1)
        cv2.putText(img, f"{v:g}", (px(v) - 12, h - b + 20), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    for v in np.linspace(y0, y1, 6):
        cv2.line(img, (l - 5, py(v)), (l, py(v)), (0, 0, 0), 1)
        cv2.line(img, (l + 1, py(v)), (w - r - 1, py(v)), (230, 230, 230), 1)
        cv2.putText(img, f"{v:.2f}", (8, py(v) + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, xlabel, (w // 2 - 60, h - 12), font, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, ylabel, (8, t - 10), font, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, title, (l + 120, 22), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    if series:  # legend box, top right
        lw = 48 + 8 * max(len(n) for n in series)
        cv2.rectangle(img, (w - r - lw - 6, t + 4), (w - r - 4, t + 10 + 18 * len(series)), (255, 255, 255), -1)
        cv2.rectangle(img, (w - r - lw - 6, t + 4), (w - r - 4, t + 10 + 18 * len(series)), (160, 160, 160), 1)
    for i, (name, vals) in enumerate(series.items()):
        c = _COLOURS_BGR[i % len(_COLOURS_BGR)]
        pts = [(px(a), py(v)) for a, v in zip(xs, np.asarray(vals, dtype=float)) if np.isfinite(v)]
        dashed = "PPN" in name
        for p, q in zip(pts[:-1], pts[1:]):
            if dashed:
                n = max(2, int(math.hypot(q[0] - p[0], q[1] - p[1]) // 8))
                for k in range(0, n, 2):
                    a = (p[0] + (q[0] - p[0]) * k // n, p[1] + (q[1] - p[1]) * k // n)
                    e = (p[0] + (q[0] - p[0]) * (k + 1) // n, p[1] + (q[1] - p[1]) * (k + 1) // n)
                    cv2.line(img, a, e, c, 2, cv2.LINE_AA)
            else:
                cv2.line(img, p, q, c, 2, cv2.LINE_AA)
        for p in pts:
            cv2.circle(img, p, 4, c, -1, cv2.LINE_AA)
    for i, name in enumerate(series):  # legend entries drawn last, over the lines
        c = _COLOURS_BGR[i % len(_COLOURS_BGR)]
        ly, lx = t + 20 + 18 * i, w - r - 48 - 8 * max(len(n) for n in series)
        cv2.line(img, (lx, ly - 4), (lx + 25, ly - 4), c, 2)
        cv2.putText(img, name, (lx + 32, ly), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    path = Path(path)
    if not cv2.imwrite(str(path), img):
        raise ConfigError(f"study: cannot write {path}")
    return path


# --------------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------------


def run_study(cfg: StudyConfig, out_dir: str | Path, *, dataset: str | Path | None = None,
              target_dataset: str | Path | None = None, progress: bool = True,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the whole study into ``out_dir`` (every stage is skipped when its output is complete,
    so an interrupted study resumes). ``dataset`` / ``target_dataset``: reuse a speckle dataset
    with linear passes as the source / the target scenes instead of generating one.

    Returns the result written to ``out_dir/study.json`` (``rows``, ``source_epe``,
    ``degradation``, ``orderings``, ``curves``, ``timings_s``)."""
    import torch

    from synth.train.loop import TrainConfig, load_model, train

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def stage(name: str) -> Callable[[], None]:
        t0 = time.perf_counter()
        log(f"[study] {name} ...")
        return lambda: timings.__setitem__(name, round(time.perf_counter() - t0, 1))

    done = stage("generate")
    source = Path(dataset) if dataset is not None else generate(cfg, out / "source", cfg.num_source, cfg.source_seed, progress)
    tscenes = (Path(target_dataset) if target_dataset is not None
               else generate(cfg, out / "target_scenes", cfg.num_target, cfg.target_seed, progress))
    done()

    done = stage("sweeps (re-development of the linear passes)")
    one = lambda d: {k: [v] for k, v in d.items()}
    domains = {
        "speckle": source,
        "textured": sweep(source, out / "domains" / "textured", one(cfg.textured), cfg.workers, progress)[0],
        "target": sweep(tscenes, out / "domains" / "target", one(cfg.target_shift), cfg.workers, progress)[0],
    }
    curve_roots = {
        "ambient": sweep(tscenes, out / "curves" / "ambient", {"ambient.level": list(cfg.ambient_levels)}, cfg.workers, progress),
        "crosstalk": sweep(tscenes, out / "curves" / "crosstalk", {"sensor.crosstalk": list(cfg.crosstalks)}, cfg.workers, progress),
    }
    done()

    done = stage("training")
    device = "cuda" if torch.cuda.is_available() else "cpu"
    models: dict[str, Any] = {}
    for name in cfg.runs:
        dom, inp, _ = TRAIN_RUNS[name]
        run_dir = out / "runs" / name
        tc = TrainConfig(dataset=(str(domains[dom]),), input=inp, masks=cfg.masks, **cfg.train)
        final = run_dir / "model_final.pth"
        if not final.is_file():
            log(f"[study] train {name}: {dom} domain, {inp} input, {tc.steps} steps")
            train(tc, run_dir, resume=(run_dir / "checkpoint.pth").is_file(), progress=progress, device=device)
        models[name] = load_model(final, map_location=device)[0]
    done()

    done = stage("evaluation")
    preds = _predictors(models)
    target_folders = all_folders(domains["target"])
    rows: list[dict[str, Any]] = []
    for name in TABLE_RUNS:
        for inp in INPUTS:
            m = score(preds[name](inp), target_folders, cfg.masks)
            rows.append({"method": "small" if cfg.train.get("model", "small") == "small" else cfg.train["model"],
                         "run": name, "train_label": TRAIN_RUNS[name][2], "eval_input": inp, **m})
    for inp in INPUTS:
        m = score(preds["sgbm"](inp), target_folders, cfg.masks)
        rows.append({"method": "sgbm", "run": "sgbm", "train_label": f"(no training, {inp.upper()} input)",
                     "eval_input": inp, **m})
    source_epe = {}
    for name in cfg.runs:
        dom, inp, _ = TRAIN_RUNS[name]
        source_epe[name] = score(preds[name](inp), heldout_folders(domains[dom]), cfg.masks)["epe"]
    for inp in INPUTS:
        source_epe[f"sgbm_{inp}"] = score(preds["sgbm"](inp), heldout_folders(domains["speckle"]), cfg.masks)["epe"]
    done()

    done = stage("robustness curves")
    rgb_net = "speckle_rgb" if "speckle_rgb" in models else "textured_rgb"
    curve_methods = {"SGBM RGB": ("sgbm", "rgb"), "SGBM PPN": ("sgbm", "ppn"),
                     f"net {rgb_net} RGB": (rgb_net, "rgb"), "net speckle_ppn PPN": ("speckle_ppn", "ppn")}
    curves: dict[str, Any] = {}
    for axis, roots, xs, xlabel in (("ambient", curve_roots["ambient"], cfg.ambient_levels, "ambient level (x nominal)"),
                                    ("crosstalk", curve_roots["crosstalk"], cfg.crosstalks, "sensor crosstalk c")):
        series = {label: [score(preds[m](inp), all_folders(root), cfg.masks)["epe"] for root in roots]
                  for label, (m, inp) in curve_methods.items()}
        png = line_plot_png(out / f"curve_{axis}.png", xs, series, xlabel, "EPE (px)",
                            f"EPE vs {axis} (target scenes, {cfg.masks})")
        curves[axis] = {"x": list(xs), "series": series, "png": str(png)}
    done()

    timings["total"] = round(time.perf_counter() - t_all, 1)
    result = {
        "config": asdict(cfg),
        "domains": {k: str(v) for k, v in domains.items()},
        "num_target_samples": len(target_folders),
        "rows": rows,
        "source_epe": source_epe,
        "degradation": degradation_ratios(rows, source_epe),
        "orderings": check_orderings(rows),
        "curves": curves,
        "timings_s": timings,
        "device": device,
    }
    (out / "study.json").write_text(json.dumps(result, indent=2, default=str) + "\n", encoding="utf-8")
    (out / "table.txt").write_text(format_table(result) + "\n", encoding="utf-8")
    return result


def study_config(mode: str, **overrides: Any) -> StudyConfig:
    """A preset of :data:`STUDY_MODES` with field overrides (``train`` is merged, not replaced)."""
    if mode not in STUDY_MODES:
        raise ConfigError(f"--mode: {mode!r} is not one of {', '.join(STUDY_MODES)}")
    base = STUDY_MODES[mode]
    if "train" in overrides:
        overrides["train"] = {**base.train, **overrides["train"]}
    return replace(base, **overrides)
