"""``synth.studies.domain_gap``: the statistics (CIs against closed forms, the holds / fails / not
resolved logic, the plateau rule, the ablation verdicts), the factors' settings against their
physics, and the whole study on a tiny configuration (renders counted, sweeps reusing them,
every figure recomputed from the per-seed scores it reports)."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import torch

from synth.errors import ConfigError
from synth.studies.domain_gap import (
    ABLATION_NETS,
    CLAIMS,
    FACTORS,
    STUDY_MODES,
    TABLE_RUNS,
    TRAIN_RUNS,
    Claim,
    MeanCI,
    NominalCamera,
    PlateauConfig,
    StudyConfig,
    compare,
    evaluate_claim,
    factor_verdict,
    mean_ci,
    plateau_reached,
    rewrite_report,
    run_study,
    study_config,
)
from synth.studies.domain_gap.factors import CROSSTALK_LEAK
from synth.studies.domain_gap.plots import errorbar_plot_png

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Student-t quantiles t_{0.975, dof} from tables (not from scipy): dof 1, 2, 4.
T975 = {1: 12.706204736174705, 2: 4.302652729911275, 4: 2.7764451051977987}


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("values", [[1.0, 2.0, 3.0], [2.0, 4.0], [0.3, 0.1, 0.7, 0.2, 0.9]])
def test_mean_ci_matches_the_closed_form(values):
    v = np.asarray(values)
    n = v.size
    s = math.sqrt(((v - v.mean()) ** 2).sum() / (n - 1))
    c = mean_ci(values)
    assert c.mean == pytest.approx(v.mean())
    assert c.half_width == pytest.approx(T975[n - 1] * s / math.sqrt(n), rel=1e-9)
    assert c.lo == pytest.approx(v.mean() - c.half_width) and c.n == n


def test_mean_ci_edge_cases():
    assert mean_ci([2.0, 2.0, 2.0]).half_width == 0.0
    assert mean_ci([2.0]).half_width == math.inf  # one seed: no interval
    assert mean_ci([1.0, math.inf]).half_width == math.inf
    with pytest.raises(ConfigError, match="no values"):
        mean_ci([])
    assert MeanCI.from_dict(mean_ci([1.0, 3.0]).as_dict()) == mean_ci([1.0, 3.0])


def _ci(mean, half):
    return MeanCI(mean, half, 3)


def test_less_claim_holds_fails_or_is_not_resolved():
    c = Claim("a beats b", "less", ("x", "rgb"), ("y", "rgb"))
    status = lambda a, b: evaluate_claim(c, {("x", "rgb"): a, ("y", "rgb"): b})["status"]  # noqa: E731
    assert status(_ci(1.0, 0.2), _ci(2.0, 0.2)) == "holds"
    assert status(_ci(2.0, 0.2), _ci(1.0, 0.2)) == "fails"
    assert status(_ci(1.0, 0.6), _ci(2.0, 0.6)) == "not resolved"  # means differ, CIs overlap
    assert status(_ci(2.0, 0.6), _ci(1.0, 0.6)) == "not resolved"
    assert compare(_ci(1.0, 0.5), _ci(2.0, 0.5)) == "overlap"  # touching intervals do not separate


def test_best_and_worst_claims():
    keys = [(r, i) for r in TABLE_RUNS for i in ("rgb", "ppn")]
    cis = {k: _ci(5.0 + j, 0.1) for j, k in enumerate(keys)}
    best, worst = Claim("b", "best", keys[0]), Claim("w", "worst", keys[-1])
    assert evaluate_claim(best, cis)["status"] == "holds" and evaluate_claim(worst, cis)["status"] == "holds"
    cis[keys[1]] = _ci(5.1, 0.1)  # overlaps the best, nothing below it: not resolved
    assert evaluate_claim(best, cis)["status"] == "not resolved"
    cis[keys[1]] = _ci(4.0, 0.1)  # another row is resolved better: fails
    r = evaluate_claim(best, cis)
    assert r["status"] == "fails" and r["b"] == "/".join(keys[1])
    cis[keys[2]] = _ci(20.0, 0.1)  # resolved worse than the claimed worst
    assert evaluate_claim(worst, cis)["status"] == "fails"
    assert len(CLAIMS) == 5 and {c.kind for c in CLAIMS} == {"less", "best", "worst"}


def test_plateau_rule():
    cfg = PlateauConfig(val_every_steps=100, window_evals=2, min_rel_improvement=0.05, min_steps=200, max_steps=1000)
    steps = [100, 200, 300, 400]
    assert plateau_reached(steps, [4.0, 3.0, 2.99, 2.98], cfg)  # (3.0 - 2.98) / 3.0 = 0.7 % < 5 %
    assert not plateau_reached(steps, [4.0, 3.0, 2.5, 2.4], cfg)  # 20 % better in the window
    assert plateau_reached(steps, [4.0, 3.0, 3.2, 3.1], cfg)  # worse in the window: plateau
    assert not plateau_reached(steps[:2], [4.0, 4.0], cfg)  # not more evaluations than the window
    assert not plateau_reached([10, 20, 30], [4.0, 4.0, 4.0], cfg)  # before min_steps
    with pytest.raises(ConfigError, match="multiple"):
        PlateauConfig(val_every_steps=100, max_steps=250)


def test_verdicts():
    def pts(rgb, ppn):  # EPE 2.0 px at zero strength: the "no change" margin is ±0.2 px
        zero = {lab: {"delta": MeanCI(0.0, 0.0, 3).as_dict(), "epe": MeanCI(2.0, 0.1, 3).as_dict()} for lab in ABLATION_NETS}
        one = {"RGB-trained": {"delta": _ci(*rgb).as_dict()}, "PPN-trained": {"delta": _ci(*ppn).as_dict()}}
        return [zero, one]

    v = lambda rgb, ppn: factor_verdict(pts(rgb, ppn))["verdict"]  # noqa: E731
    assert v((2.0, 0.5), (0.05, 0.1)) == "neutralised"
    assert v((2.0, 0.5), (-0.5, 0.1)) == "neutralised"  # PPN even improves
    assert v((2.0, 0.5), (0.6, 0.2)) == "reduced"
    assert v((2.0, 0.5), (1.8, 0.5)) == "not neutralised"
    assert v((0.05, 0.1), (1.0, 0.2)) == "PPN only"
    assert v((0.05, 0.1), (-0.05, 0.1)) == "harmless"
    assert v((-0.5, 0.1), (0.0, 0.15)) == "harmless"
    # resolved from 0 but inside the margin: no change that matters (not "neutralised")
    assert v((0.02, 0.01), (0.01, 0.01)) == "harmless"
    assert v((0.15, 0.1), (0.01, 0.01)) == "neutralised"  # [0.05, 0.25] reaches past the margin
    # an interval around 0 but wider than the margin is not "no effect"
    assert v((0.1, 0.5), (0.05, 0.1)) == "not resolved"
    assert v((2.0, 0.5), (0.5, 1.0)) == "not resolved"
    assert factor_verdict(pts((2.0, 0.5), (0.05, 0.1)))["margin_px"]["PPN-trained"] == pytest.approx(0.2)


# --------------------------------------------------------------------------------------------
# Factors against their physics
# --------------------------------------------------------------------------------------------


NOMINAL = NominalCamera(
    fx_px=170.6484641638225, width_px=160, height_px=100, focal_length_mm=12.0, f_number=4.0, transmittance=0.9,
    focus_distance_m=0.75, near_z_m=0.5, wb_gains=(1.3, 1.0, 1.4),
    sensor={"saturation_e": 4665600.0, "gain_dn_per_e": 8.74e-4, "dark_noise_e": 86.4, "dsnu_e": 12.0,
            "dark_current_e_per_s": 720.0, "projector_gain": 1.0, "ambient_level": 1.0})


def test_factor_settings_follow_the_physics():
    from synth.dataset.sweep import check_key
    from synth.rig.lens import aperture_radius_m, circle_of_confusion_px, working_f_number

    # the zero (or nominal) strength is the nominal camera: no sweep at all
    for name, s0 in {"ambient": 1.0, "crosstalk": 0.0, "white_balance": 0.0, "defocus": 0.0, "chromatic_aberration": 0.0,
                     "projector_gamma": 1.0, "dlp_imbalance": 0.0, "rectification": 0.0, "noise": 1.0,
                     "isp_rendering": 0.0}.items():
        assert FACTORS[name].settings(s0, NOMINAL) == {}, name
    # rectification: the right camera's pitch shifts its rectified image by fx·tan(angle) = s px
    rot = FACTORS["rectification"].settings(0.6, NOMINAL)["optics_right.rectification_error.rotation_deg"]
    assert NOMINAL.fx_px * math.tan(math.radians(rot[0])) == pytest.approx(0.6) and rot[1:] == [0.0, 0.0]
    # defocus: the circle of confusion at z_near equals the strength; the etendue stays nominal
    d = FACTORS["defocus"].settings(1.0, NOMINAL)
    big_n = d["optics.f_number"]
    coc = circle_of_confusion_px(0.5, 0.75, aperture_radius_m(12.0, big_n), NOMINAL.fx_px)
    assert coc == pytest.approx(1.0, rel=1e-5) and d["optics.defocus"] == "depth"
    etendue = lambda n, t: t / working_f_number(n, 12.0, 0.75) ** 2  # noqa: E731
    assert etendue(big_n, d["optics.transmittance"]) == pytest.approx(etendue(4.0, 0.9), rel=1e-6)
    # chromatic aberration: blue moves s px at the image corner (radius 94.3 px)
    ppm = FACTORS["chromatic_aberration"].settings(0.6, NOMINAL)["optics.lateral_ca_ppm"]
    assert abs(ppm[2]) * 1e-6 * math.hypot(80, 50) == pytest.approx(0.6) and ppm[1] == 0.0
    # crosstalk: rows sum to 1 (energy preserving), asymmetric
    m = np.asarray(FACTORS["crosstalk"].settings(0.2, NOMINAL)["sensor.crosstalk_matrix"])
    assert np.allclose(m.sum(1), 1.0) and not np.allclose(m, m.T) and np.allclose(CROSSTALK_LEAK.sum(1), 0.0)
    # noise x4: a pixel of 1/16 the area: same exposure (light/well), 4x the relative shot noise
    nz = FACTORS["noise"].settings(4.0, NOMINAL)
    light = nz["sensor.projector_gain"]
    assert nz["sensor.saturation_e"] / light == pytest.approx(NOMINAL.sensor["saturation_e"])
    shot_rel = lambda e: 1 / math.sqrt(e)  # noqa: E731
    assert shot_rel(0.5 * nz["sensor.saturation_e"]) / shot_rel(0.5 * 4665600.0) == pytest.approx(4.0)
    assert nz["sensor.saturation_e"] * nz["sensor.gain_dn_per_e"] == pytest.approx(4665600.0 * 8.74e-4)  # same DN
    assert FACTORS["noise"].settings(0.0, NOMINAL) == {"sensor.noise": False}
    # DLP: strength s = a colour cycle s x the device's (4 cycles per frame), exposure not synchronised
    dlp = FACTORS["dlp_imbalance"].settings(2.0, NOMINAL)
    assert dlp["projector.sequence.cycles_per_frame"] == 2 and dlp["sensor.auto_exposure_sync"] == "free"
    with pytest.raises(ConfigError, match="4/k"):
        FACTORS["dlp_imbalance"].settings(3.0, NOMINAL)
    wb = FACTORS["white_balance"].settings(0.5, NOMINAL)["isp.wb_gains"]
    assert wb == pytest.approx([1.3 * 1.5, 1.0, 1.4 / 1.5])
    # every sweep factor's keys are accepted by synth sweep; the gamma's need a render (refused)
    for name, f in FACTORS.items():
        strengths = STUDY_MODES["quick"].factors[name]
        for k in f.settings(strengths[-1], NOMINAL):
            if f.needs_render:
                with pytest.raises(ConfigError):
                    check_key(k)
            else:
                check_key(k)


def test_config_checks(tmp_path):
    with pytest.raises(ConfigError, match="target_seed"):
        StudyConfig(source_seed=1, target_seed=1)
    with pytest.raises(ConfigError, match="need"):
        StudyConfig(runs=("speckle_ppn", "textured_rgb", "textured_ppn"))  # the ablation's RGB net is missing
    with pytest.raises(ConfigError, match="at least 2"):
        StudyConfig(seeds=(0,))
    with pytest.raises(ConfigError, match="unknown study factor 'defokus'.*did you mean 'defocus'"):
        StudyConfig(factors={"defokus": (0.0, 1.0)})
    with pytest.raises(ConfigError, match="set by the study"):
        StudyConfig(train={"steps": 5})
    q = study_config("quick", train={"lr": 5e-4}, plateau={"max_steps": 400})
    assert q.train["crop_hw"] == STUDY_MODES["quick"].train["crop_hw"] and q.plateau.max_steps == 400
    assert all(len(v) >= 3 for v in STUDY_MODES["quick"].factors.values())
    assert len(STUDY_MODES["quick"].seeds) >= 3 and set(STUDY_MODES["quick"].factors) == set(FACTORS)
    p = errorbar_plot_png(tmp_path / "p.png", ["0", "1", "2"], {"a": ([1, 2, float("nan")], [0.1, math.inf, 0]),
                                                                "b": ([2, 1, 0.5], [0, 0, 0])}, "x", "y", "t")
    assert p.read_bytes()[:8] == PNG_SIGNATURE


# --------------------------------------------------------------------------------------------
# The whole study, tiny
# --------------------------------------------------------------------------------------------


TINY_FACTORS = {"ambient": (0.0, 1.0, 4.0), "projector_gamma": (1.0, 2.2), "dlp_imbalance": (0.0, 2.0)}


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    cfg = StudyConfig(
        generate_overrides=("rig.resolution_scale=0.05",), num_source=5, num_target=2, seeds=(0, 1),
        factors=TINY_FACTORS, target_factors={"projector_gamma": 2.2, "rectification": 0.3},
        train={"crop_hw": (32, 64), "batch": 1, "lr": 1e-3},
        plateau=PlateauConfig(val_every_steps=1, window_evals=1, min_rel_improvement=0.5, min_steps=1, max_steps=3),
        workers=1,
    )
    out = tmp_path_factory.mktemp("study") / "s"
    return run_study(cfg, out, progress=False, log=lambda s: None), out


@pytest.mark.render
def test_renders_once_and_sweeps_the_rest(study):
    res, out = study
    # Mitsuba renders: the source, the unseen scenes once nominal, once with the uncompensated gamma
    # (shared by the target and the gamma ablation); nothing else
    rendered = {r["name"]: r["rendered_now"] for r in res["renders"]}
    assert rendered == {"source": 5, "target_nominal": 2, "target_projector_gamma_2.2": 2}
    assert res["renders"][2]["overrides"] == {"pattern.precompensate": False, "rig.projector.response.model": "gamma",
                                              "rig.projector.response.gamma": 2.2}
    assert res["target_settings"]["render"] == res["renders"][2]["overrides"]
    nominal = out / "renders" / "target_nominal"
    for name, a in res["ablation"].items():
        for p in a["points"]:
            if p["how"] == "sweep":  # a sweep of the nominal render: its GT and passes are links to it
                disp = os.path.join(p["dataset"], "samples", "000000", "disp0.pfm")
                proj = os.path.join(p["dataset"], "samples", "000000", "proj0.exr")
                assert os.path.islink(disp) and os.path.islink(proj)
                assert os.path.realpath(proj) == str((nominal / "samples" / "000000" / "proj0.exr").resolve())
        hows = [p["how"] for p in a["points"]]
        assert hows == (["nominal", "render"] if name == "projector_gamma" else
                        ["sweep", "nominal", "sweep"] if name == "ambient" else ["nominal", "sweep"])
    # the DLP points record the imbalance they produced: none synchronised, some unsynchronised
    dlp = res["ablation"]["dlp_imbalance"]["points"]
    assert dlp[0]["measured"] == pytest.approx(0.0, abs=1e-9) and dlp[1]["measured"] > 0.5
    # the target: the gamma render, re-developed with the rectification residual (measured in meta.json)
    meta = json.loads(open(os.path.join(res["domains"]["target"], "samples", "000000", "meta.json")).read())
    assert meta["rectification_vertical_disparity_px"]["rms_px"] == pytest.approx(0.3, abs=0.05)


@pytest.mark.render
def test_every_figure_comes_from_the_per_seed_scores(study):
    res, out = study
    for r in res["rows"]:
        if r["method"] == "sgbm":
            assert r["epe"]["half_width"] == 0.0
            continue
        assert r["epe"] == mean_ci([p["epe"] for p in r["per_seed"]]).as_dict()
        assert r["d1"] == mean_ci([p["d1"] for p in r["per_seed"]]).as_dict()
        assert all(p["n_images"] == 2 for p in r["per_seed"])
    assert len([r for r in res["rows"] if r["method"] != "sgbm"]) == 6
    cis = {(r["run"], r["eval_input"]): MeanCI.from_dict(r["epe"]) for r in res["rows"] if r["method"] != "sgbm"}
    assert [o["status"] for o in res["orderings"]] == [evaluate_claim(c, cis)["status"] for c in CLAIMS]
    for name, s in res["source"].items():
        assert s["beats_sgbm"] == (MeanCI.from_dict(s["epe"]).hi < s["sgbm_epe"])
    for name, a in res["ablation"].items():
        pts = a["points"]
        for lab in ABLATION_NETS:
            zero = pts[0][lab]["epe"]["values"]
            for p in pts:
                assert p[lab]["delta"] == mean_ci(np.subtract(p[lab]["epe"]["values"], zero)).as_dict()
        assert a["verdict"] == factor_verdict(pts)
    # training: every run x seed stopped by the rule or the cap, and recorded which
    for name in TRAIN_RUNS:
        for seed in ("0", "1"):
            r = res["training"][name][seed]
            assert r["stop_reason"] == ("plateau" if r["plateaued"] else "step cap")
            assert r["plateaued"] == plateau_reached(r["val_steps"], r["val_epe"], PlateauConfig(
                val_every_steps=1, window_evals=1, min_rel_improvement=0.5, min_steps=1, max_steps=3))
            assert r["stop_step"] <= 3
            # the kept model is the checkpoint of the best validation
            assert r["selected_step"] == r["val_steps"][int(np.argmin(r["val_epe"]))]
            ckpt = torch.load(out / "runs" / name / f"seed{seed}" / "model_study.pth", weights_only=False)
            assert ckpt["step"] == r["selected_step"]


@pytest.mark.render
def test_report_and_plots(study):
    res, out = study
    md = (out / "study.md").read_text()
    for name in TINY_FACTORS:
        assert (out / f"ablation_{name}.png").read_bytes()[:8] == PNG_SIGNATURE
        assert f"ablation_{name}.png" in md
    for png in ("table1_epe.png", "training_val_epe.png"):
        assert (out / png).read_bytes()[:8] == PNG_SIGNATURE and png in md
    for o in res["orderings"]:
        assert f"| {o['claim']} | **{o['status']}** |" in md
    assert "## Conclusions" in md and "## Full mode" in md and "synth study --mode full" in md
    assert res["full_mode_estimate"]["cpu_hours"]["render_cpu_h"] > 0
    assert json.loads((out / "study.json").read_text())["rows"][0]["epe"] == res["rows"][0]["epe"]
    # the report can be rewritten from study.json alone (the decision rules re-applied)
    saved = json.loads((out / "study.json").read_text())
    broken = {**saved, "orderings": [{**o, "status": "tampered"} for o in saved["orderings"]]}
    for a in broken["ablation"].values():
        a["verdict"] = {**a["verdict"], "verdict": "tampered"}
    (out / "study.json").write_text(json.dumps(broken))
    (out / "study.md").unlink()
    rewritten = rewrite_report(out)
    assert [o["status"] for o in rewritten["orderings"]] == [o["status"] for o in res["orderings"]]
    assert {k: a["verdict"] for k, a in rewritten["ablation"].items()} == {k: a["verdict"] for k, a in res["ablation"].items()}
    assert "tampered" not in (out / "study.md").read_text() and rewritten["timings_s"] == res["timings_s"]
    # a second run resumes: nothing is rendered or trained again (the kept models stay untouched)
    models = sorted(out.glob("runs/*/seed*/model_study.pth"))
    stamps = [(p, p.stat().st_mtime_ns) for p in models]
    again = run_study(StudyConfig(**{**res_config(res)}), out, progress=False, log=lambda s: None)
    assert all(r["rendered_now"] == 0 for r in again["renders"])
    assert again["rows"] == res["rows"] and again["training"] == res["training"]
    assert models and all(p.stat().st_mtime_ns == t for p, t in stamps)


def res_config(res):
    c = dict(res["config"])
    c["generate_overrides"] = tuple(c["generate_overrides"])
    c["seeds"] = tuple(c["seeds"])
    c["runs"] = tuple(c["runs"])
    c["train"] = {**c["train"], "crop_hw": tuple(c["train"]["crop_hw"])}
    c["plateau"] = PlateauConfig(**c["plateau"])
    return c


# --------------------------------------------------------------------------------------------
# The package's shape (issue 18, part 3)
# --------------------------------------------------------------------------------------------


def test_the_study_package_keeps_its_shape():
    import ast
    from pathlib import Path

    import synth.studies.domain_gap as pkg

    root = Path(pkg.__file__).parent
    pools, plotting = {}, {}
    for path in sorted(root.glob("*.py")):
        text = path.read_text(encoding="utf-8")
        assert len(text.splitlines()) <= 400, f"{path.name}: {len(text.splitlines())} lines (at most 400)"
        for node in ast.walk(ast.parse(text)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for n in names:
                if n.split(".")[0] in ("multiprocessing", "concurrent"):
                    pools.setdefault(path.name, set()).add(n)
                if n.split(".")[0] == "matplotlib":
                    plotting.setdefault(path.name, set()).add(n)
    # every process pool of the study goes through one helper (the lead swaps it for the
    # project's executor), and matplotlib is the plots module's business only
    assert set(pools) == {"jobs.py"} and set(plotting) == {"plots.py"}
    jobs = ast.parse((root / "jobs.py").read_text(encoding="utf-8"))
    users = {f.name for f in ast.walk(jobs) if isinstance(f, ast.FunctionDef)
             and any(isinstance(n, (ast.Import, ast.ImportFrom)) and any(
                 (a.name if isinstance(n, ast.Import) else n.module or "").split(".")[0] in ("multiprocessing", "concurrent")
                 for a in n.names) for n in ast.walk(f))}
    assert users == {"_map"}
