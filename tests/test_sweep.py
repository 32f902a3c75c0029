"""``synth sweep``: a variant is bit-identical to a direct ``synth generate`` with the same
parameters, never touches Mitsuba, keeps the dataset layout (GT linked to the source) and
records what it swept. Source datasets are real (tiny, 96x60) renders made once per module."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from synthtest import TINY_RENDER
from synthtest import run_synth as synth
from synthtest import tiny_config as write_tiny_config

from synth.config import GenerateConfig
from synth.errors import ConfigError
from synth.dataset.sweep import (
    SweepAxis,
    make_plan,
    parse_axis,
    plan_variants,
    split_values,
    variant_config,
)

IMAGES = ("im0.png", "im1.png", "raw0.png", "raw1.png", "ppn0.png", "ppn1.png")
GT = ("disp0.pfm", "disp1.pfm", "depth0.exr", "depth1.exr", "mask0nocc.png", "mask1nocc.png", "mask0lit.png",
      "mask1lit.png", "calib.txt", "scene.yaml", "normal0.exr", "normal1.exr", "proj0.exr", "amb1.exr")
NUM = 2
REPO = Path(__file__).resolve().parents[1]




def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def samples(ds: Path) -> list[Path]:
    return sorted(p for p in (ds / "samples").iterdir() if p.name.isdigit())


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory) -> Path:
    # Auto exposure on, with the presets' 50 ms cap (render_configs/default.yaml, paper.yaml): the
    # sweep must meter every variant from the stored passes exactly as generate meters the render
    # (and with a fixed exposure, the binned 117 µm pixels of these 96x60 renders saturate: 73 %
    # of the pixels at 10 ms, where equal images prove little). The metered exposure here is
    # ~0.3 ms, under one DLP colour cycle (4.2 ms): with the presets' sequence its anti-flicker
    # sync would floor it at one cycle (12x over), so the projector shows its primaries
    # continuously. A neutral ISP (no WB gains, identity CCM) keeps the 1 - 3c closed form of
    # the crosstalk test exact: unequal WB gains turn the common-mode part that crosstalk adds
    # into modulation.
    return write_tiny_config(tmp_path_factory.mktemp("cfg") / "tiny.yaml", seed=5,
                             rig={**TINY_RENDER["rig"], "projector": {"sequence": {"model": "continuous"}}},
                             camera={"sensor": {"auto_exposure": True, "exposure_s": 0.05, "auto_exposure_sync": "free"},
                                     "isp": {"white_balance": "none", "ccm": "identity"}})


@pytest.fixture(scope="module")
def source(tiny_config, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("src") / "ds"
    synth("generate", "--config", str(tiny_config), "--num", str(NUM), "--out", str(out), "--no-progress")
    return out


@pytest.fixture(scope="module")
def swept(source, tmp_path_factory) -> Path:
    """2 crosstalk values x 2 demosaicers over the source (v000..v003, last key fastest)."""
    out = tmp_path_factory.mktemp("sweep") / "sw"
    synth("sweep", str(source), "--set", "sensor.crosstalk=0,0.1", "--set", "isp.demosaic=bilinear,ea",
          "--out", str(out), "--no-progress")
    return out


# ------------------------------------------------------------------------------------------
# Equivalence with synth generate (real renders)
# ------------------------------------------------------------------------------------------


@pytest.mark.render
@pytest.mark.parametrize("variant, overrides", [
    ("v000", ["camera.sensor.crosstalk=0", "camera.isp.demosaic=bilinear"]),
    ("v002", ["camera.sensor.crosstalk=0.1", "camera.isp.demosaic=bilinear"]),
    ("v003", ["camera.sensor.crosstalk=0.1", "camera.isp.demosaic=ea"]),
])
def test_variant_is_bit_identical_to_direct_generate(swept: Path, tiny_config: Path, tmp_path: Path,
                                                     variant: str, overrides: list[str]) -> None:
    direct = tmp_path / "direct"
    args = ["generate", "--config", str(tiny_config), "--num", str(NUM), "--out", str(direct), "--no-progress"]
    for o in overrides:
        args += ["--set", o]
    synth(*args)
    for s in samples(direct):
        for name in ("scene.yaml", "proj0.exr", "amb1.exr"):  # precondition: the same render
            assert digest(swept / variant / "samples" / s.name / name) == digest(s / name), (
                f"{s.name} {name}: the direct render differs from the source (did the code change between runs?)")
        for name in (*IMAGES, "ppn0.exr", "ppn1.exr"):
            assert digest(swept / variant / "samples" / s.name / name) == digest(s / name), f"{variant} {s.name} {name}"
        a = json.loads((s / "meta.json").read_text())
        b = json.loads((swept / variant / "samples" / s.name / "meta.json").read_text())
        assert a["config"] == b["config"] and a["cameras"] == b["cameras"] and a["seed"] == b["seed"]


@pytest.mark.render
def test_zero_change_sweep_reproduces_source(source: Path, swept: Path, tmp_path: Path) -> None:
    """A sweep that sets the source's own values reproduces its images; so does the grid point
    of ``swept`` with crosstalk 0 (no mixing, like the default None) and the source's demosaicer."""
    cfg = json.loads((source / "dataset.json").read_text())["config"]["camera"]
    demosaic, level = cfg["isp"]["demosaic"], cfg["sensor"]["ambient_level"]
    assert demosaic in ("bilinear", "ea")  # a point of the swept grid
    out = tmp_path / "zero"
    synth("sweep", str(source), "--set", f"isp.demosaic={demosaic}", "--set", f"ambient.level={level}", "--out",
          str(out), "--no-progress")
    same = {"bilinear": "v000", "ea": "v001"}[demosaic]  # crosstalk 0 x (bilinear, ea)
    for s in samples(source):
        for name in (*IMAGES, "ppn0.exr", "ppn1.exr"):
            assert digest(out / "v000" / "samples" / s.name / name) == digest(s / name), f"{s.name} {name}"
            assert digest(swept / same / "samples" / s.name / name) == digest(s / name), f"{s.name} {name}"


@pytest.mark.render
def test_crosstalk_changes_images_and_scales_modulation_by_1_minus_3c(source: Path, swept: Path) -> None:
    """Symmetric mixing M = (1-3c) I + c J keeps a + b cos(...)'s offset and scales the
    three-phase (zero-sum) part by 1 - 3c, so the PPN modulation b drops by that factor, times
    the ratio of the exposures (times the auto gain) the auto exposure metered for the two
    variants (recorded in meta.json; the mixing lowers the brightest channel, so the exposure
    grows by 3-6 % here)."""
    from synth.io import read_exr, read_png

    for s in samples(source):
        for name in IMAGES:
            assert digest(swept / "v002" / "samples" / s.name / name) != digest(swept / "v000" / "samples" / s.name / name), name
        m0 = read_exr(swept / "v000" / "samples" / s.name / "ppn0.exr")["modulation"]
        m1 = read_exr(swept / "v002" / "samples" / s.name / "ppn0.exr")["modulation"]
        sensors = [json.loads((swept / v / "samples" / s.name / "meta.json").read_text())["cameras"][0]["sensor"]
                   for v in ("v000", "v002")]
        # the light collected and amplified: exposure x the auto gain (at the 50 ms cap the gain rises)
        # (metered per variant; equal where both variants end at the cap with the largest gain)
        t0, t1 = (x["exposure_s_used"] * x["auto_exposure"]["gain_factor"] for x in sensors)
        lit = read_png(s / "mask0lit.png") > 0
        sel = lit & (m0 > np.percentile(m0[lit], 50))  # well-modulated pixels: noise bias small
        assert sel.sum() > 500
        ratio = float(np.median(m1[sel] / m0[sel])) * t0 / t1
        print(f"{s.name}: modulation ratio / exposure ratio = {ratio:.4f} (1 - 3c = 0.7)")
        # measured 0.712-0.725: a little above 0.7, as the noise biases |(X, Y)| upwards more on
        # the weaker (mixed) modulation; without the exposure correction 0.78-0.80
        assert ratio == pytest.approx(1 - 3 * 0.1, abs=0.03)


@pytest.mark.render
def test_mitsuba_is_never_used(source: Path, tmp_path: Path) -> None:
    """The sweep runs in a process where importing mitsuba/drjit and calling the backend raise."""
    out = tmp_path / "nomi"
    script = textwrap.dedent(f"""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("mitsuba", "drjit"):
                    raise ImportError("sweep must not import " + name)
        sys.meta_path.insert(0, Block())
        import synth.render.backend
        def refuse():
            raise RuntimeError("synth.render.backend.mitsuba() called by a sweep")
        synth.render.backend.mitsuba = refuse
        from synth.cli import main
        rc = main(["sweep", {str(source)!r}, "--set", "sensor.crosstalk=0.05,0.1", "--set", "ppn.decoder=paper",
                   "--out", {str(out)!r}, "--no-progress"])
        assert rc == 0, rc
        assert not [m for m in sys.modules if m.split(".")[0] in ("mitsuba", "drjit")]
        print("OK")
    """)
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and r.stdout.strip().endswith("OK"), r.stdout + r.stderr
    assert len(samples(out / "v001")) == NUM


# ------------------------------------------------------------------------------------------
# Layout, meta, GT links
# ------------------------------------------------------------------------------------------


@pytest.mark.render
def test_variant_is_a_dataset_and_records_its_parameters(source: Path, swept: Path) -> None:
    sj = json.loads((swept / "sweep.json").read_text())
    assert [v["name"] for v in sj["variants"]] == ["v000", "v001", "v002", "v003"]
    assert sj["variants"][2]["parameters"] == {"sensor.crosstalk": 0.1, "isp.demosaic": "bilinear"}
    src_manifest = json.loads((source / "manifest.json").read_text())
    for v in sj["variants"]:
        vd = swept / v["name"]
        manifest = json.loads((vd / "manifest.json").read_text())
        assert manifest["num_samples"] == NUM and manifest["splits"] == src_manifest["splits"]
        for split in ("train", "val", "test"):
            assert (vd / "splits" / f"{split}.txt").read_text() == (source / "splits" / f"{split}.txt").read_text()
        ds_cfg = json.loads((vd / "dataset.json").read_text())["config"]
        assert yaml.safe_load((vd / "config.yaml").read_text()) == ds_cfg
        for s in samples(vd):
            meta = json.loads((s / "meta.json").read_text())
            assert meta["sweep"]["parameters"] == v["parameters"]
            assert meta["sweep"]["resolved"] == {"camera.sensor.crosstalk": v["parameters"]["sensor.crosstalk"],
                                                 "camera.isp.demosaic": v["parameters"]["isp.demosaic"]}
            assert meta["config"] == ds_cfg
            assert meta["config"]["camera"]["sensor"]["crosstalk"] == v["parameters"]["sensor.crosstalk"]
            for cam in meta["cameras"]:  # what the camera stages actually ran with
                assert cam["sensor"]["config"]["crosstalk"] == v["parameters"]["sensor.crosstalk"]
                assert cam["isp"]["demosaic"]["method"] == v["parameters"]["isp.demosaic"]
            assert meta["seed"] == json.loads((source / "samples" / s.name / "meta.json").read_text())["seed"]


@pytest.mark.render
def test_gt_files_link_to_the_source(source: Path, swept: Path, tmp_path: Path) -> None:
    for s in samples(swept / "v002"):
        src = source / "samples" / s.name
        for name in GT:
            assert (s / name).is_symlink() and not os.path.isabs(os.readlink(s / name)), name
            assert os.path.samefile(s / name, src / name), name
        for name in IMAGES:
            assert not (s / name).is_symlink()
    assert os.path.samefile(swept / "v000" / "pattern.png", source / "pattern.png")
    # relative links survive moving source and sweep together: copy both (links as links) under
    # a new root, keeping their relative position, and read the GT through the moved links
    root = Path(os.path.commonpath([source.resolve(), swept.resolve()]))
    moved = tmp_path / "moved"
    for tree in (source, swept):
        shutil.copytree(tree, moved / tree.resolve().relative_to(root), symlinks=True)
    s = moved / swept.resolve().relative_to(root) / "v000" / "samples" / "000000"
    link = s / "disp0.pfm"
    assert link.is_symlink()
    assert Path(os.path.realpath(link)).is_relative_to(moved.resolve()), os.path.realpath(link)
    assert digest(link) == digest(source / "samples" / "000000" / "disp0.pfm")
    copied = tmp_path / "copied"
    synth("sweep", str(source), "--set", "sensor.crosstalk=0.05", "--copy-gt", "--out", str(copied), "--no-progress")
    for s in samples(copied / "v000"):
        for name in GT:
            assert not (s / name).is_symlink() and digest(s / name) == digest(source / "samples" / s.name / name)


@pytest.mark.render
def test_a_variant_can_be_swept_again(swept: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    synth("sweep", str(swept / "v002"), "--set", "isp.demosaic=ea", "--out", str(out), "--no-progress")
    for s in samples(out / "v000"):  # (0.1, bilinear) -> (0.1, ea) == v003
        for name in IMAGES:
            assert digest(s / name) == digest(swept / "v003" / "samples" / s.name / name)


@pytest.mark.render
def test_existing_output_needs_resume(source: Path, swept: Path) -> None:
    args = ["sweep", str(source), "--set", "sensor.crosstalk=0,0.1", "--set", "isp.demosaic=bilinear,ea",
            "--out", str(swept), "--no-progress"]
    r = synth(*args, check=False)
    assert r.returncode == 1 and "--resume" in r.stderr
    before = digest(swept / "v003" / "samples" / "000001" / "im0.png")
    shutil.rmtree(swept / "v003" / "samples" / "000001")
    synth(*args, "--resume")
    assert digest(swept / "v003" / "samples" / "000001" / "im0.png") == before
    r = synth("sweep", str(source), "--set", "sensor.crosstalk=0.2", "--out", str(swept), "--resume", check=False)
    assert r.returncode == 1 and "another sweep" in r.stderr


@pytest.mark.render
def test_dataset_without_linear_passes_is_refused(source: Path, tmp_path: Path) -> None:
    broken = tmp_path / "nolin"
    shutil.copytree(source, broken)
    ds = json.loads((broken / "dataset.json").read_text())
    ds["config"]["export"]["write_linear_passes"] = False
    (broken / "dataset.json").write_text(json.dumps(ds))
    r = synth("sweep", str(broken), "--set", "sensor.crosstalk=0.1", "--out", str(tmp_path / "o"), check=False)
    assert r.returncode == 2 and "write_linear_passes=false" in r.stderr
    assert not (tmp_path / "o").exists()
    missing = tmp_path / "missing"
    shutil.copytree(source, missing)
    (missing / "samples" / "000001" / "amb1.exr").unlink()
    r = synth("sweep", str(missing), "--set", "sensor.crosstalk=0.1", "--out", str(tmp_path / "o"), check=False)
    assert r.returncode == 2 and "amb1.exr" in r.stderr and not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------
# Keys, values, plans (no rendering)
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("key", ["rig.baseline_m=0.1,0.2", "pattern.scramble=none", "scene.num_objects=3",
                                 "render.projector_spp=8", "seed=1,2", "ambient.illuminant=A",
                                 "projector.fov_x_deg=40"])
def test_refused_knobs_exit_2_and_point_to_generate(key: str, tmp_path: Path, capsys) -> None:
    from synth.cli import main

    out = tmp_path / "never"
    assert main(["sweep", str(tmp_path / "nods"), "--set", key, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "synth generate" in err and key.split("=")[0] in err
    assert not out.exists()


def test_refused_knob_in_a_grid_file(tmp_path: Path, capsys) -> None:
    from synth.cli import main

    grid = tmp_path / "g.yaml"
    grid.write_text("sensor.crosstalk: [0, 0.1]\nrig.resolution_scale: [0.1, 0.2]\n")
    assert main(["sweep", str(tmp_path), "--grid", str(grid), "--out", str(tmp_path / "o")]) == 2
    assert "synth generate" in capsys.readouterr().err


def test_invalid_value_is_refused_up_front_with_its_key_path() -> None:
    base = GenerateConfig()
    plan = make_plan([parse_axis("sensor.crosstalk=0,0.05,0.5")])
    with pytest.raises(ConfigError, match=r"camera\.sensor\.crosstalk"):
        plan_variants(base, plan)
    with pytest.raises(ConfigError, match="did you mean 'crosstalk'"):
        plan_variants(base, make_plan([parse_axis("sensor.crosstalc=0.1")]))
    with pytest.raises(ConfigError, match="did you mean 'sensor'"):
        parse_axis("sensr.crosstalk=0.1")


def test_grid_size_is_the_product_of_value_counts() -> None:
    axes = [parse_axis("sensor.crosstalk=0,0.05,0.1"), parse_axis("ambient.level=0,0.5,1,2"),
            parse_axis("isp.demosaic=bilinear,ea")]
    variants = plan_variants(GenerateConfig(), make_plan(axes))
    assert len(variants) == 3 * 4 * 2
    combos = {tuple(v.parameters.values()) for v in variants}
    assert len(combos) == 24
    assert variants[1].parameters == {"sensor.crosstalk": 0, "ambient.level": 0, "isp.demosaic": "ea"}
    assert variants[-1].config.camera.sensors()[1].ambient_level == 2.0  # both cameras


def test_random_k_is_k_distinct_grid_points_deterministic_in_seed() -> None:
    axes = [SweepAxis("sensor.crosstalk", (0.0, 0.05, 0.1, 0.2)), SweepAxis("ambient.level", (0.0, 0.5, 1.0, 2.0)),
            SweepAxis("isp.demosaic", ("bilinear", "ea", "vng", "malvar2004"))]

    def draw(seed: int) -> list[tuple]:
        vs = plan_variants(GenerateConfig(), make_plan(axes, num_random=7, seed=seed))
        return [tuple(v.parameters.values()) for v in vs]

    a = draw(1)
    assert len(a) == 7 and len(set(a)) == 7
    grid = {tuple(v.parameters.values()) for v in plan_variants(GenerateConfig(), make_plan(axes))}
    assert set(a) <= grid
    assert draw(1) == a and draw(2) != a
    with pytest.raises(ConfigError, match="only 64"):
        make_plan(axes, num_random=65)


def test_shipped_grid_files(tmp_path: Path) -> None:
    from synth.dataset.sweep import load_grid

    for name, n in (("sweep_crosstalk.yaml", 20), ("sweep_ambient.yaml", 12)):
        axes, settings = load_grid(REPO / "render_configs" / name)
        assert len(plan_variants(GenerateConfig(), make_plan(axes, settings=settings))) == n, name


def test_values_are_yaml_split_at_top_level_commas() -> None:
    assert split_values("0,0.05, 0.1") == ["0", "0.05", "0.1"]
    ax = parse_axis("isp.wb_gains=[1,1,1],[2,1.5,1]")
    assert ax.values == ([1, 1, 1], [2, 1.5, 1])
    assert parse_axis("sensor.noise=true,false").values == (True, False)
    assert parse_axis("sensor.crosstalk=null,0.1").values == (None, 0.1)
    cfg, _ = variant_config(GenerateConfig(), {"isp.white_balance": "fixed", "isp.wb_gains": [2, 1.5, 1]})
    assert cfg.camera.isp.wb_gains == (2.0, 1.5, 1.0)


def test_aliases_resolve_to_config_paths() -> None:
    base = GenerateConfig()
    cfg, resolved = variant_config(base, {"sensor_right.crosstalk": 0.1})
    left, right = cfg.camera.sensors()
    assert left.crosstalk is None and right.crosstalk == 0.1
    assert right.serial == base.camera.sensors()[1].serial  # the effective right camera, one knob changed
    assert resolved == {"camera.sensor_right.crosstalk": 0.1}
    cfg, resolved = variant_config(cfg, {"sensor.exposure_s": 0.02, "projector.gain": 0.5})
    assert [s.exposure_s for s in cfg.camera.sensors()] == [0.02, 0.02]  # explicit right gets it too
    assert [s.projector_gain for s in cfg.camera.sensors()] == [0.5, 0.5]
    assert "camera.sensor_right.exposure_s" in resolved
    cfg, _ = variant_config(base, {"camera.sensor.exposure_s": 0.02, "ppn.decoder": "paper", "camera.wb_illuminant": "D65"})
    assert cfg.camera.sensors()[1].exposure_s == 0.02 and cfg.ppn.decoder == "paper"
    assert cfg.camera.wb_illuminant == "D65"
