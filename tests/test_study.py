"""``synth.studies.domain_gap``: the statistics against closed forms and independent references
(variance components, the crossed bootstrap's standard error, Holm, the MDE and design size, the
orderings' holds / fails / not resolved logic), the factors' settings against their physics, and
the whole study on a tiny configuration: renders counted, every figure recomputed from the
per-image scores it stores, and two runs (one worker, then two) giving the same study.json."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from synth.errors import ConfigError
from synth.studies.domain_gap import (
    ABLATION_NETS,
    CLAIMS,
    FACTORS,
    STUDY_MODES,
    TABLE_RUNS,
    Claim,
    NominalCamera,
    StudyConfig,
    StatsSettings,
    evaluate_claims,
    rewrite_report,
    run_study,
    strip_timing,
    study_config,
)
from synth.studies.domain_gap.factors import CROSSTALK_LEAK, CROSSTALK_LEAK_RIGHT, WB_ILLUMINANTS
from synth.studies.domain_gap.plots import errorbar_plot_png
from synth.studies.domain_gap.statistics import (
    compare_arms,
    comparison_variance,
    crossed_bootstrap,
    design_size,
    holm,
    mde,
    p_less,
    paired_effect,
    variance_components,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: standard normal quantiles from tables (not from scipy)
Z95, Z80, Z99 = 1.6448536269514722, 0.8416212335729143, 2.3263478740408408


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def test_variance_components_match_the_anova_decomposition():
    rng = np.random.default_rng(0)
    e = rng.normal(size=(4, 7)) + np.arange(4)[:, None] * 0.5 + np.arange(7)[None, :] * 0.2
    vc = variance_components(e)
    r, j = e.shape
    # independent reference: sums of squares of the two-way layout without replication
    grand = e.sum() / e.size
    ss_rep = j * sum((e[i].sum() / j - grand) ** 2 for i in range(r))
    ss_scene = r * sum((e[:, k].sum() / r - grand) ** 2 for k in range(j))
    ss_res = ((e - grand) ** 2).sum() - ss_rep - ss_scene
    ms_rep, ms_scene, ms_res = ss_rep / (r - 1), ss_scene / (j - 1), ss_res / ((r - 1) * (j - 1))
    assert vc["residual"] == pytest.approx(ms_res)
    assert vc["seed"] == pytest.approx(max(0.0, (ms_rep - ms_res) / j))
    assert vc["scene"] == pytest.approx(max(0.0, (ms_scene - ms_res) / r))
    # a large simulated crossed design recovers its generating variances
    big = rng.normal(0, 0.3, (40, 1))[:, :1] + rng.normal(0, 0.5, (1, 300)) + rng.normal(0, 0.2, (40, 300))
    vb = variance_components(big)
    assert vb["seed"] == pytest.approx(0.09, rel=0.35) and vb["scene"] == pytest.approx(0.25, rel=0.2)
    assert vb["residual"] == pytest.approx(0.04, rel=0.05)


def test_crossed_bootstrap_standard_errors():
    rng = np.random.default_rng(1)
    # scene variation only: the SE of the grand mean is that of the column means (s / √J, with
    # the bootstrap's (n-1)/n); replicate variation only: s_r / √R
    cols = rng.normal(0, 1.0, 50)
    e = np.tile(cols, (3, 1))
    d = crossed_bootstrap(e, None, np.random.default_rng(2), 20000)
    assert np.std(d) == pytest.approx(cols.std(ddof=0) / math.sqrt(50), rel=0.05)
    rows = rng.normal(0, 1.0, 6)
    e = np.tile(rows[:, None], (1, 20))
    d = crossed_bootstrap(e, None, np.random.default_rng(3), 20000)
    assert np.std(d) == pytest.approx(rows.std(ddof=0) / math.sqrt(6), rel=0.05)
    # two arms on the same scenes: the shared scene effect cancels in the difference
    a, b = np.tile(cols, (3, 1)) + 1.0, np.tile(cols, (4, 1))
    d = crossed_bootstrap(a, b, np.random.default_rng(4), 2000)
    assert np.allclose(d, 1.0)
    with pytest.raises(ConfigError, match="different images"):
        crossed_bootstrap(a, b[:, :10], np.random.default_rng(5), 10)


def test_p_values_holm_and_mde():
    assert p_less(np.full(999, -1.0)) == pytest.approx(1 / 1000)
    assert p_less(np.array([-1.0, 1.0] * 500)) == pytest.approx(501 / 1001)
    # Holm, against a step-down written out: p_(k) x (m - k + 1), running max, cap 1
    p = [0.04, 0.001, 0.03, 0.2, 0.011]
    order = sorted(range(5), key=lambda i: p[i])
    ref, run = [0.0] * 5, 0.0
    for k, i in enumerate(order):
        run = max(run, min(1.0, (5 - k) * p[i]))
        ref[i] = run
    assert holm(p) == pytest.approx(ref)
    assert mde(0.1, 0.05, 0.8) == pytest.approx((Z95 + Z80) * 0.1)
    assert mde(0.1, 0.01, 0.8) == pytest.approx((Z99 + Z80) * 0.1)
    # design size: seed variance only, two arms: Var = 2 σ² / R, so R = 2 σ² (z + z)² / Δ²
    vc = {"seed": 0.04, "scene": 0.0, "residual": 0.0}
    need = design_size(0.1, vc, vc, 0.0, 5, 20, 0.05, 0.8)
    assert need["replicates"] == math.ceil(2 * 0.04 * (Z95 + Z80) ** 2 / 0.01)
    assert need["images"] is None  # more scenes cannot remove the seed variance
    assert comparison_variance(vc, vc, 0.0, 5, 20) == pytest.approx(2 * 0.04 / 5)


def _claim_rows(shift: dict, noise: float = 0.05, reps: int = 5, images: int = 30):
    rng = np.random.default_rng(7)
    scene = rng.normal(2.0, 0.5, images)
    rows = {}
    for k, (run, inp) in enumerate((r, i) for r in TABLE_RUNS for i in ("rgb", "ppn")):
        rows[(run, inp)] = scene[None, :] + shift.get((run, inp), 1.0 + 0.01 * k) + rng.normal(0, noise, (reps, images))
    return rows


def test_orderings_hold_fail_or_stay_unresolved():
    t = StatsSettings(draws=2000)
    # the paper's picture: speckle+PPN on PPN best, textured RGB on PPN worst, the rest in between
    paper = {("speckle_ppn", "ppn"): 0.0, ("textured_ppn", "ppn"): 0.5, ("textured_rgb", "rgb"): 1.0,
             ("textured_ppn", "rgb"): 1.2, ("speckle_ppn", "rgb"): 0.7, ("textured_rgb", "ppn"): 3.0}
    res = evaluate_claims(_claim_rows(paper), t)
    assert [r["status"] for r in res] == ["holds"] * 5
    assert all(r["p_holm"] >= r["p"] for r in res) and all(r["comparison"]["mde"] > 0 for r in res)
    # the reverse picture fails every claim
    rev = {k: 3.0 - v for k, v in paper.items()}
    assert [r["status"] for r in evaluate_claims(_claim_rows(rev), t)] == ["fails"] * 5
    # no differences, much noise: nothing resolved, and a design that would resolve it is named
    flat = {k: 1.0 for k in paper}
    res = evaluate_claims(_claim_rows(flat, noise=1.0), t)
    assert {r["status"] for r in res} == {"not resolved"}
    # one run on two inputs is compared paired by replicate; two runs are not
    by = {r["claim"]: r for r in evaluate_claims(_claim_rows(paper), t)}
    assert by[CLAIMS[2].text]["comparison"]["paired"] and not by[CLAIMS[1].text]["comparison"]["paired"]
    assert len(CLAIMS) == 5 and {c.kind for c in CLAIMS} == {"less", "best", "worst"}
    one = Claim("x beats y", "less", ("speckle_ppn", "ppn"), ("textured_rgb", "rgb"))
    assert evaluate_claims(_claim_rows(paper), t, (one,))[0]["p_holm"] == pytest.approx(
        evaluate_claims(_claim_rows(paper), t, (one,))[0]["p"])  # a family of one: no correction


def test_paired_effect_and_compare():
    t = StatsSettings(draws=2000)
    rng = np.random.default_rng(3)
    base = rng.normal(2.0, 0.4, (4, 25))
    harm = paired_effect(base, base + 0.3 + rng.normal(0, 0.02, base.shape), "h", t)
    assert harm["estimate"] == pytest.approx(0.3, abs=0.01) and harm["p_harm"] < 0.001 and harm["p_help"] > 0.99
    same = compare_arms(base, base, "s", t, paired=True)
    assert same["estimate"] == 0.0 and same["p_less"] == 1.0


# --------------------------------------------------------------------------------------------
# Factors against their physics
# --------------------------------------------------------------------------------------------


NOMINAL = NominalCamera(
    fx_px=170.6484641638225, width_px=160, height_px=100, focal_length_mm=12.0, f_number=4.0, transmittance=0.9,
    focus_distance_m=0.75, near_z_m=0.5, wb_gains=(1.3, 1.0, 1.4),
    sensor={"saturation_e": 4665600.0, "gain_dn_per_e": 8.74e-4, "dark_noise_e": 86.4, "dsnu_e": 12.0,
            "dark_current_e_per_s": 720.0, "projector_gain": 1.0, "ambient_level": 1.0}, ambient_ratio_rendered=2.0)


def test_factor_settings_follow_the_physics():
    from synth.dataset.sweep import check_key
    from synth.rig.lens import aperture_radius_m, circle_of_confusion_px, working_f_number

    for name, s0 in {"crosstalk": 0.0, "white_balance": 0.0, "defocus": 0.0, "chromatic_aberration": 0.0,
                     "projector_gamma": 1.0, "dlp_imbalance": 0.0, "rectification": 0.0, "noise": 1.0,
                     "isp_rendering": 0.0}.items():
        assert FACTORS[name].settings(s0, NOMINAL) == {}, name
    # ambient: an absolute ratio; the scenes are rendered at 2.0, so 0.5 is a quarter of the pass
    assert FACTORS["ambient"].settings(0.5, NOMINAL) == {"ambient.level": 0.25}
    assert FACTORS["ambient"].settings(0.0, NOMINAL) == {"ambient.level": 0.0}
    with pytest.raises(ConfigError, match="outside"):
        FACTORS["ambient"].settings(3.0, NOMINAL)
    rot = FACTORS["rectification"].settings(0.6, NOMINAL)["optics_right.rectification_error.rotation_deg"]
    assert NOMINAL.fx_px * math.tan(math.radians(rot[0])) == pytest.approx(0.6) and rot[1:] == [0.0, 0.0]
    d = FACTORS["defocus"].settings(1.0, NOMINAL)
    coc = circle_of_confusion_px(0.5, 0.75, aperture_radius_m(12.0, d["optics.f_number"]), NOMINAL.fx_px)
    assert coc == pytest.approx(1.0, rel=1e-5) and d["optics.defocus"] == "depth"
    etendue = lambda n, t: t / working_f_number(n, 12.0, 0.75) ** 2  # noqa: E731
    assert etendue(d["optics.f_number"], d["optics.transmittance"]) == pytest.approx(etendue(4.0, 0.9), rel=1e-6)
    ppm = FACTORS["chromatic_aberration"].settings(0.6, NOMINAL)["optics.lateral_ca_ppm"]
    assert abs(ppm[2]) * 1e-6 * math.hypot(80, 50) == pytest.approx(0.6) and ppm[1] == 0.0
    # crosstalk per camera: each matrix energy preserving (rows sum to 1), the two cameras differ
    x = FACTORS["crosstalk"].settings(0.2, NOMINAL)
    left, right = np.asarray(x["sensor.crosstalk_matrix"]), np.asarray(x["sensor_right.crosstalk_matrix"])
    assert np.allclose(left.sum(1), 1.0) and np.allclose(right.sum(1), 1.0) and not np.allclose(left, right)
    assert np.allclose(CROSSTALK_LEAK.sum(1), 0.0) and np.allclose(CROSSTALK_LEAK_RIGHT.sum(1), 0.0)
    # white balance: an illuminant mismatch, by name
    assert FACTORS["white_balance"].settings(3.0, NOMINAL)["camera.wb_illuminant"] == WB_ILLUMINANTS[3] == "A"
    with pytest.raises(ConfigError, match="0..3"):
        FACTORS["white_balance"].settings(1.5, NOMINAL)
    # noise x12 at the 12x12-binned pixel: the native pixel; same DN scale, 12x the relative shot noise
    nz = FACTORS["noise"].settings(12.0, NOMINAL)
    assert nz["sensor.saturation_e"] * 144 == pytest.approx(NOMINAL.sensor["saturation_e"])
    assert nz["sensor.saturation_e"] * nz["sensor.gain_dn_per_e"] == pytest.approx(4665600.0 * 8.74e-4)
    assert (1 / math.sqrt(0.5 * nz["sensor.saturation_e"])) / (1 / math.sqrt(0.5 * 4665600.0)) == pytest.approx(12.0)
    dlp = FACTORS["dlp_imbalance"].settings(2.0, NOMINAL)
    assert dlp["projector.sequence.cycles_per_frame"] == 2 and dlp["sensor.auto_exposure_sync"] == "free"
    with pytest.raises(ConfigError, match="4/k"):
        FACTORS["dlp_imbalance"].settings(3.0, NOMINAL)
    # every sweep factor's keys are accepted by synth sweep; the gamma's need a render (refused)
    for name, f in FACTORS.items():
        for k in f.settings(STUDY_MODES["quick"].factors[name][-1], NOMINAL):
            if f.needs_render:
                with pytest.raises(ConfigError):
                    check_key(k)
            else:
                check_key(k)


def test_config_checks(tmp_path):
    with pytest.raises(ConfigError, match="must differ"):
        StudyConfig(source_seed=1, target_seed=1)
    with pytest.raises(ConfigError, match="need"):
        StudyConfig(runs=("speckle_ppn", "textured_rgb", "textured_ppn"))
    with pytest.raises(ConfigError, match="at least 2"):
        StudyConfig(seeds=(0,))
    with pytest.raises(ConfigError, match="unknown study factor 'defokus'.*did you mean 'defocus'"):
        StudyConfig(factors={"defokus": (0.0, 1.0)})
    with pytest.raises(ConfigError, match="set by the study"):
        StudyConfig(train={"steps": 5})
    with pytest.raises(ConfigError, match="positive_control"):
        StudyConfig(positive_control=("rectification", 7.0))
    q = study_config("quick", train={"lr": 5e-4}, steps=400)
    assert q.train["crop_hw"] == STUDY_MODES["quick"].train["crop_hw"] and q.steps == 400
    assert set(STUDY_MODES) == {"quick", "gpu", "full"}
    assert set(STUDY_MODES["quick"].factors) == set(FACTORS) and len(STUDY_MODES["quick"].seeds) >= 5
    p = errorbar_plot_png(tmp_path / "p.png", ["0", "1", "2"], {"a": ([1, 2, float("nan")], [0.1, math.inf, 0]),
                                                                "b": ([2, 1, 0.5], [0, 0, 0])}, "x", "y", "t")
    assert p.read_bytes()[:8] == PNG_SIGNATURE


# --------------------------------------------------------------------------------------------
# The whole study, tiny
# --------------------------------------------------------------------------------------------


def tiny(workers: int) -> StudyConfig:
    return StudyConfig(
        generate_overrides=("rig.resolution_scale=0.05", "pattern.cell_px=40", "render.projector_spp=4",
                            "render.ambient_spp=16"), num_source=5, num_sceneflow=5,
        num_target=2, seeds=(0, 1), steps=2, train_fraction=0.67,
        factors={"ambient": (0.0, 0.1, 0.5), "projector_gamma": (1.0, 2.2), "rectification": (0.0, 2.0)},
        positive_control=("rectification", 2.0), tests=StatsSettings(draws=200), noise_scenes=1, workers=workers,
        # the quick mode's samples per pixel are sized for its noise budget; a tiny study needs few
        sceneflow_scene={**StudyConfig().sceneflow_scene, "render.ambient_spp": 16},
        ablation_render={"render.projector_spp": 4, "render.ambient_spp": 16},
        train={"crop_hw": (32, 64), "batch": 1, "lr": 1e-3, "loss": "l1",
               "model_kwargs": {"refine": "warp", "full_res_regression": True}})


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "s"
    return run_study(tiny(1), out, progress=False, log=lambda s: None), out


@pytest.mark.render
def test_renders_once_and_sweeps_the_rest(study):
    res, out = study
    made = {k: v["num_samples"] for k, v in res["renders"].items() if "same_as" not in v}
    # source, SceneFlow analogue, target scenes (source devices), the target's gamma render, the
    # ablation's scenes at one ambient ratio and its gamma re-render: nothing else
    assert made == {"source": 5, "sceneflow": 5, "target_scenes": 2, "target_render": 2, "ablation": 2,
                    "ablation_projector_gamma_2.2": 2}
    assert res["renders"]["target_render"]["overrides"]["rig.projector.response.gamma"] == 2.2
    assert res["renders"]["ablation"]["overrides"]["scene.ambient_ratio_range"] == [0.5, 0.5]
    ablation = out / "renders" / "ablation"
    link = out / res["datasets"]["ablation/nominal"]["path"] / "samples" / "000000" / "proj0.exr"
    assert os.path.islink(link) and os.path.realpath(link) == str((ablation / "samples" / "000000" / "proj0.exr").resolve())
    meta = json.loads((out / res["datasets"]["target"]["path"] / "samples" / "000000" / "meta.json").read_text())
    assert meta["rectification_vertical_disparity_px"]["rms_px"] == pytest.approx(0.6, abs=0.1)
    assert meta["cameras"][0]["ppn"]["encoding"] == "cos_sin_visibility" and "8-bit" in meta["cameras"][0]["ppn"]["input"]
    # the ablation's ambient points are absolute ratios of the one render
    pts = {p["strength"]: p for p in res["ablation_points"]["ambient"]}
    level = res["nominal_camera"]["sensor"]["ambient_level"]  # the config's (1/144: a native pixel's light)
    assert res["sweeps"][f"ablation/{pts[0.1]['point']}"]["settings"]["ambient.level"] == pytest.approx(0.2 * level)
    # replicates: own subsets of the training split
    reps = res["replicates"]
    assert reps["speckle/r0"]["train_indices"] != reps["speckle/r1"]["train_indices"]
    assert all(len(r["train_indices"]) == round(0.67 * r["of"]) < r["of"] for r in reps.values())


@pytest.mark.render
def test_every_figure_comes_from_the_per_image_scores(study):
    res, out = study
    sc, a = res["scores"], res["analysis"]
    n_t = len(res["samples"]["target/rgb"])
    assert n_t == 2
    for run in res["config"]["runs"]:
        for k in (0, 1):
            s = sc[f"{run}/r{k}"]
            assert all(len(v) == len(res["samples"][key]) for key, v in s.items() if key in res["samples"])
            assert all(set(r) >= {"epe", "d1", "bad1", "bad2"} for v in s.values() for r in v)
    for row in a["target_table"]:
        key = f"target/{row['input']}"
        vals = [r["epe"] for r in sc["sgbm"][key]] if row["run"] == "sgbm" else \
            [r["epe"] for k in (0, 1) for r in sc[f"{row['run']}/r{k}"][key]]
        assert row["epe"]["estimate"] == pytest.approx(sum(vals) / len(vals))
        assert row["epe"]["lo"] <= row["epe"]["estimate"] <= row["epe"]["hi"]
    assert [o["claim"] for o in a["orderings"]] == [c.text for c in CLAIMS]
    assert all(o["status"] in ("holds", "fails", "not resolved") for o in a["orderings"])
    for r in a["in_domain"].values():
        assert r["beats_sgbm"] == (r["epe"]["p_holm"] < 0.05 and r["bad1"]["p_holm"] < 0.05)
    pc = a["positive_control"]
    assert pc["factor"] == "rectification" and set(pc["nets"]) == set(ABLATION_NETS)
    for ab in a["ablation"].values():
        zero = ab["points"][0]
        for p in ab["points"]:
            for lab, (run, inp) in ABLATION_NETS.items():
                d = [x["epe"] - y["epe"] for k in (0, 1) for x, y in
                     zip(sc[f"{run}/r{k}"][f"ablation/{p['point']}/{inp}"], sc[f"{run}/r{k}"][f"ablation/{zero['point']}/{inp}"])]
                assert p[lab]["delta"]["estimate"] == pytest.approx(sum(d) / len(d), abs=1e-12)
    # fixed-length training, annealed, the final model kept
    for key, r in res["training"].items():
        assert r["steps"] == 2 and (out / "runs" / key / "model_final.pth").is_file()
        assert r["final_lr"] < r["peak_lr"]
    env = res["environment"]
    assert env["torch"].startswith("2.") and env["threads"] == 1 and env["deterministic"] is True
    for b in res["noise_budget"].values():
        assert all({"image_ratio", "phase_ratio", "ok"} <= set(v) for v in b.values())


@pytest.mark.render
def test_report_plots_and_rewrite(study):
    res, out = study
    md = (out / "study.md").read_text()
    for name in res["config"]["factors"]:
        assert (out / f"ablation_{name}.png").read_bytes()[:8] == PNG_SIGNATURE and f"ablation_{name}.png" in md
    for png in ("table1_epe.png", "training_loss.png"):
        assert (out / png).read_bytes()[:8] == PNG_SIGNATURE and png in md
    for o in res["analysis"]["orderings"]:
        assert f"| {o['claim']} | **{o['status']}** |" in md
    for section in ("## Positive control", "## The paper's orderings", "## Conclusions", "## Modes and cost",
                    "target scenes, source camera", "load average"):
        assert section in md
    saved = json.loads((out / "study.json").read_text())
    broken = {**saved, "analysis": {**saved["analysis"], "orderings": [{**o, "status": "tampered"}
                                                                       for o in saved["analysis"]["orderings"]]}}
    (out / "study.json").write_text(json.dumps(broken))
    (out / "study.md").unlink()
    rewritten = rewrite_report(out)
    assert rewritten["analysis"] == saved["analysis"] and "tampered" not in (out / "study.md").read_text()


@pytest.mark.render
def test_two_runs_give_the_same_study(study, tmp_path):
    """Issue 25: the same settings, another folder, two workers instead of one (another pool
    scheduling): the same study.json apart from timing and load; a rerun into the first folder
    renders and trains nothing."""
    from synth.io.text import json_text

    res, out = study
    again = run_study(tiny(2), tmp_path / "s2", progress=False, log=lambda s: None)
    a, b = strip_timing(res), strip_timing(again)
    a["config"].pop("workers"), b["config"].pop("workers")
    a["environment"].pop("workers"), b["environment"].pop("workers")
    # compared as study.json stores them: a noise figure with no pixels to measure (NaN, e.g. the
    # phase of the projector-off SceneFlow analogue) is null there, and NaN != NaN in a dict
    assert json.loads(json_text(a)) == json.loads(json_text(b))
    models = sorted(out.glob("runs/*/r*/model_final.pth"))
    stamps = [(p, p.stat().st_mtime_ns) for p in models]
    resumed = run_study(tiny(1), out, progress=False, log=lambda s: None)
    assert all(r.get("rendered_now", 0) == 0 for r in resumed["renders"].values())
    assert json.loads(json_text(strip_timing(resumed)["scores"])) == json.loads(json_text(strip_timing(res)["scores"]))
    assert models and all(p.stat().st_mtime_ns == t for p, t in stamps)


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
    # no module of the study starts a process pool of its own: its one pool helper (jobs._map) is
    # the project's pool (synth.dataset.executors.pool_map), and matplotlib is the plots module's
    # business only
    assert pools == {} and set(plotting) == {"plots.py"}
    jobs = ast.parse((root / "jobs.py").read_text(encoding="utf-8"))
    users = {f.name for f in ast.walk(jobs) if isinstance(f, ast.FunctionDef)
             and any(isinstance(n, ast.ImportFrom) and n.module == "synth.dataset.executors"
                     and any(a.name == "pool_map" for a in n.names) for n in ast.walk(f))}
    assert users == {"_map"}


# --------------------------------------------------------------------------------------------
# The study presets' camera: light and well scale together
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["study_quick.yaml", "study_full.yaml"])
def test_a_study_sensor_pixel_collects_the_light_its_full_well_describes(preset):
    """The presets shrink the rig but keep the paper camera's physics: a sensor pixel of the
    nominal camera collects the light of as many native IMX249 pixels (5.86 um, full well 32,400
    e-) as its full well describes (quick: one; full: a 2x2 bin), so that the auto exposure lands
    where the real camera's would. The sensor pixel's light is its etendue (the render pixel's over
    the native factor b² of the mosaic) times ``projector_gain``."""
    from synth.camera.sensor import pixel_etendue_m2_sr
    from synth.config import load_config
    from synth.data import preset_path
    from synth.pipeline import GenerationContext
    from synth.rig.lens import working_f_number

    cfg = load_config(preset_path(preset))
    setup = GenerationContext.build(cfg).camera_setups()[0]
    s, o = setup.sensor, setup.optics
    light = setup.etendue_m2_sr / setup.native_factor**2 * s.projector_gain
    n = working_f_number(o.f_number, setup.camera.focal_length_mm, o.focus_distance_m) if o.thin_lens else o.f_number
    one_native = pixel_etendue_m2_sr(setup.camera.native_pixel_pitch_um, n, o.transmittance)
    assert s.ambient_level == s.projector_gain
    assert light / one_native == pytest.approx(s.saturation_e / 32_400.0, rel=1e-6)
