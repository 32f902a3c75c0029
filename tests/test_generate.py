"""End-to-end ``synth generate``: files, determinism, each view's GT in its files, the projected
pattern in the rendered passes, bad configs (kill -9 and ``--resume``: tests/test_reliability.py).

Real (tiny) Mitsuba renders through the real CLI in subprocesses."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from synthtest import run_synth as synth
from synthtest import tiny_config as write_tiny_config

from synth.io import read_calib, read_pfm, read_png

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.render

BYTE_EXACT = ("im0.png", "im1.png", "disp0.pfm", "disp1.pfm", "raw0.png", "raw1.png", "ppn0.png", "ppn1.png",
              "mask0nocc.png", "mask0lit.png")




@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory) -> Path:
    return write_tiny_config(tmp_path_factory.mktemp("cfg") / "tiny.yaml", seed=3)


@pytest.fixture(scope="module")
def reference(tiny_config, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    r = synth("generate", "--config", str(tiny_config), "--num", "3", "--out", str(out), "--no-progress")
    assert "worst GT reprojection error" in r.stdout
    return out


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_dataset_layout_and_contents(reference: Path) -> None:
    manifest = json.loads((reference / "manifest.json").read_text())
    assert manifest["num_samples"] == 3
    assert manifest["ppn_decoder"] == "standard"
    for name in ("pattern.png", "pattern_phase.exr", "config.yaml", "dataset.json"):
        assert (reference / name).is_file(), name
    lines = [line for s in ("train", "val", "test") for line in (reference / "splits" / f"{s}.txt").read_text().splitlines()]
    assert len(lines) == 3
    for line in lines:
        left, right, disp = line.split()
        assert (reference / left).is_file() and (reference / right).is_file() and (reference / disp).is_file()
    s = reference / "samples" / "000000"
    im0 = read_png(s / "im0.png")
    assert im0.dtype == np.uint8 and im0.shape == (60, 96, 3)
    raw = read_png(s / "raw0.png")
    mosaic = json.loads((s / "meta.json").read_text())["cameras"][0]["sensor"]["mosaic"]
    assert mosaic["pitch"] == "binned" and mosaic["native_factor"] == 1  # TINY_RENDER's big-pixel sensor
    assert raw.dtype == np.uint16 and raw.shape == (60, 96) and raw.max() <= 4095
    disp = read_pfm(s / "disp0.pfm")
    assert disp.dtype == np.float32 and disp.shape == (60, 96)
    finite = np.isfinite(disp)
    assert finite.any() and np.all(disp[~finite] == np.inf) and np.all(disp[finite] > 0)
    calib = read_calib(s / "calib.txt")
    # disparity = fx * B / Z on every finite pixel, with Z from depth0.exr
    from synth.io import read_exr

    z = read_exr(s / "depth0.exr")["Z"]
    fx, b_m = calib["K0"][0, 0], calib["baseline"] / 1000.0
    np.testing.assert_allclose(disp[finite], fx * b_m / z[finite], rtol=1e-6)
    assert calib["vmin"] <= disp[finite].min() and disp[finite].max() <= calib["vmax"]
    meta = json.loads((s / "meta.json").read_text())
    assert meta["ground_truth"]["check"]["passed"]
    assert meta["ground_truth"]["check"]["max_reprojection_error_px"] < 1e-2
    assert meta["ppn_decoder"] == "standard" and meta["cameras"][0]["ppn"]["decoder"] == "standard"
    assert meta["seed"] == manifest["samples"][0]["seed"]
    mask = read_png(s / "mask0nocc.png")
    assert set(np.unique(mask)) <= {0, 255}


def test_same_config_and_seed_is_byte_identical(reference: Path, tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    synth("generate", "--config", str(tiny_config), "--num", "2", "--out", str(out), "--no-progress")
    for i in range(2):
        for name in BYTE_EXACT:
            a, b = reference / "samples" / f"{i:06d}" / name, out / "samples" / f"{i:06d}" / name
            assert digest(a) == digest(b), f"sample {i} {name} differs"


def test_other_seed_differs(reference: Path, tiny_config: Path, tmp_path: Path) -> None:
    out = tmp_path / "other"
    synth("generate", "--config", str(tiny_config), "--num", "1", "--out", str(out), "--seed", "4", "--no-progress")
    assert digest(out / "samples/000000/im0.png") != digest(reference / "samples/000000/im0.png")


@pytest.mark.parametrize("ratios", [(6, 2, 2), (3, 1, 1), (1, 0, 0), (0, 2, 1)])
def test_splits_hold_the_ratios_in_every_block(ratios) -> None:
    """Every block of sum(ratios) consecutive indices holds exactly ratios[k] samples of split k,
    in a seeded order (so a sample's split never depends on N or on which samples exist)."""
    from synth.dataset.writer import SPLITS, split_of

    block = sum(ratios)
    orders = set()
    for seed in range(3):
        for b in range(6):
            got = [split_of(seed, b * block + j, ratios) for j in range(block)]
            assert tuple(got.count(name) for name in SPLITS) == ratios, (seed, b, got)
            orders.add(tuple(got))
    assert len(orders) > 1 or max(ratios) == block  # shuffled per block and seed (unless one split)


def test_manifest_splits_follow_the_configured_ratios(reference: Path, tmp_path: Path) -> None:
    """rebuild_manifest on a copy of the 3-sample reference with split_ratios 1:1:1: one sample
    per split, each listed as "left right disp" of an existing sample."""
    import shutil

    from synth.config import load_config
    from synth.dataset.writer import SPLITS, rebuild_manifest, split_of

    ds = tmp_path / "ds"
    shutil.copytree(reference, ds)
    cfg = load_config(reference / "config.yaml", ["export.split_ratios=[1,1,1]"])
    manifest = rebuild_manifest(ds, cfg)
    assert manifest["splits"] == {"train": 1, "val": 1, "test": 1}
    for name in SPLITS:
        (line,) = (ds / "splits" / f"{name}.txt").read_text().splitlines()
        left, right, disp = line.split()
        index = int(Path(left).parent.name)
        assert split_of(cfg.seed, index, (1, 1, 1)) == name
        assert (left, right, disp) == tuple(f"samples/{index:06d}/{f}" for f in ("im0.png", "im1.png", "disp0.pfm"))
    # 3 samples fill one of each split under 6:2:2 too (the first indices of a block take one of
    # every split), so only a ratio without a test split tells the configured ratios were used
    cfg_no_test = load_config(reference / "config.yaml", ["export.split_ratios=[1,2,0]"])
    assert rebuild_manifest(ds, cfg_no_test)["splits"] == {"train": 1, "val": 2, "test": 0}
    assert (ds / "splits" / "test.txt").read_text().split() == []


# ---------------------------------------------------------------------------------------------
# the files of each view are that view's GT (checked from the files alone)
# ---------------------------------------------------------------------------------------------


def _read_view(s: Path, i: int) -> dict[str, np.ndarray]:
    from synth.io import read_exr

    return {
        "disp": read_pfm(s / f"disp{i}.pfm").astype(np.float64),
        "depth": read_exr(s / f"depth{i}.exr")["Z"].astype(np.float64),
        "nocc": read_png(s / f"mask{i}nocc.png") == 255,
        "lit": read_png(s / f"mask{i}lit.png") == 255,
    }


def test_each_view_files_hold_that_views_gt(reference: Path) -> None:
    """disp1/depth1/mask1* must be the right camera's GT, not a copy of the left one. From the
    files alone (calib.txt, the dataset's config for the projector pose), per sample and view i:

    * disp_i = fx·B/depth_i;
    * left-right consistency: a non-occluded pixel's disparity lies between the disparities of
      the two other-view pixels around its match u ∓ d (0.05 px slack), for >= 99.5 % of them
      (measured: 99.75-99.98 %; the rest sit on occluding contours, where the two neighbours
      belong to different surfaces and the match falls on the far one's side. With the left GT
      written into view 1: 66-94 %);
    * a pixel whose match falls outside the other image is occluded (the border strip: on the
      left of the left view, on the right of the right view);
    * a lit pixel's 3-D point, from depth_i and camera i's pose, lies inside the projector image.
    """
    from synth.config import load_config
    from synth.rig.geometry import build_rig

    cfg = load_config(reference / "config.yaml")
    projector = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px).projector
    samples = sorted(p for p in (reference / "samples").iterdir() if p.name.isdigit())
    assert len(samples) == 3
    for s in samples:
        calib = read_calib(s / "calib.txt")
        views = [_read_view(s, i) for i in (0, 1)]
        h, w = views[0]["disp"].shape
        assert (calib["width"], calib["height"]) == (w, h)
        assert calib["doffs"] == calib["K1"][0, 2] - calib["K0"][0, 2]
        b_m = calib["baseline"] / 1000.0
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        for i, view in enumerate(views):
            other = views[1 - i]
            k = calib[f"K{i}"]
            d, z = view["disp"], view["depth"]
            finite = np.isfinite(d)
            assert np.array_equal(finite, np.isfinite(z)) and finite.mean() > 0.5
            np.testing.assert_allclose(d[finite], k[0, 0] * b_m / z[finite], rtol=1e-6)
            x = u - d if i == 0 else u + d
            inside = finite & (x >= -0.5) & (x < w - 0.5)
            strip = finite & ~inside
            cols = [np.clip(f(np.where(finite, x, 0.0)), 0, w - 1).astype(int) for f in (np.floor, np.ceil)]
            d_a, d_b = (other["disp"][v.astype(int), c] for c in cols)
            with np.errstate(invalid="ignore"):
                consistent = (d >= np.fmin(d_a, d_b) - 0.05) & (d <= np.fmax(d_a, d_b) + 0.05)
            checked = inside & view["nocc"]
            frac = float(consistent[checked].mean())
            print(f"{s.name} view{i}: {int(checked.sum())} non-occluded px, {frac:.4f} left-right consistent, "
                  f"border strip {int(strip.sum())} px")
            assert checked.sum() > 2000
            assert frac >= 0.995
            # the strip the other camera cannot see (u - d < -0.5 left, u + d > W - 0.5 right)
            assert strip.sum() > 5 * h and not np.any(view["nocc"][strip])
            assert np.median(u[strip]) < w / 4 if i == 0 else np.median(u[strip]) > 3 * w / 4
            # lit only inside the projector frustum (the point from this view's depth and pose)
            pts = np.stack([(u - k[0, 2]) / k[0, 0] * z + i * b_m, (v - k[1, 2]) / k[1, 1] * z, z], axis=-1)
            with np.errstate(invalid="ignore", divide="ignore"):
                uv = projector.project(np.where(finite[..., None], pts, 1.0))
            in_image = (uv[..., 0] >= -0.5) & (uv[..., 0] < projector.width_px - 0.5) & \
                (uv[..., 1] >= -0.5) & (uv[..., 1] < projector.height_px - 0.5)
            assert view["lit"].sum() > 0.3 * h * w
            assert not np.any(view["lit"] & ~(finite & in_image))


# ---------------------------------------------------------------------------------------------
# the projected pattern, decoded from a rendered sample folder
# ---------------------------------------------------------------------------------------------


def test_rendered_phase_is_the_pattern_at_the_projected_pixel(tiny_config: Path, tmp_path: Path) -> None:
    """``synth render scenes/plane_1m.yaml`` (the dataset path: GenerationContext, render, write),
    then from the files: undo the QE crosstalk of the linear projector pass (proj0.exr), decode
    the three-step phase, and compare it with the phase of the config's pattern at the projector
    pixel where each camera pixel's 3-D point (depth0.exr, calib.txt) projects. Only pixels whose
    footprint lies inside one speckle cell count (cells of 32 projector px here, ~2 camera px).

    Measured on 897 pixels: median |error| 1.7e-7 rad with a linear projector response, 0.17 rad
    with the default response curve (gamma 2.2: the third harmonic it adds to the decoded phase).
    A pattern flipped (or its channels reversed) before rendering gives ~π/2: the decoded phase is
    then another cell's. The 0.5 rad bound leaves room for the response curve and a projector
    defocus (the cell centres stay sharp)."""
    from synth.config import load_config
    from synth.io import read_exr
    from synth.rig.geometry import build_rig
    from synth.rig.pattern import make_pattern
    from synth.rig.spectra import camera_qe, projector_spds

    cell_px = 32
    out = tmp_path / "plane"
    synth("render", str(REPO / "scenes" / "plane_1m.yaml"), "--config", str(tiny_config), "--set",
          f"pattern.cell_px={cell_px}", "--out", str(out))
    cfg = load_config(tiny_config, [f"pattern.cell_px={cell_px}"])
    pattern = make_pattern(cfg.pattern)
    projector = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px).projector

    # M[c, k] = P_k ∫ SPD_k(λ) QE_c(λ) λ dλ: camera channel c per unit drive of primary k (up to
    # a common factor), from the shipped tables the config names
    qe, spd = camera_qe(cfg.rig.camera_qe), projector_spds(cfg.rig.projector.spds)
    wl = np.asarray(qe.wavelength_nm, dtype=np.float64)
    m = np.trapezoid(np.asarray(qe.values)[:, :, None] * np.asarray(spd.values)[:, None, :] * wl[:, None, None], wl, axis=0)
    m = m * np.asarray(cfg.rig.projector.power_w)[None, :]
    drive = np.einsum("ck,hwk->hwc", np.linalg.inv(m), read_exr(out / "proj0.exr")["RGB"].astype(np.float64))
    r, g, b = drive[..., 0], drive[..., 1], drive[..., 2]
    decoded = np.arctan2(np.sqrt(3.0) * (b - r), 2.0 * g - r - b)  # G = cos φ, R/B = cos(φ ± 2π/3)

    calib = read_calib(out / "calib.txt")
    k = calib["K0"]
    z = read_exr(out / "depth0.exr")["Z"].astype(np.float64)
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    pts = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z], axis=-1)
    uv = projector.project(pts)
    footprint = projector.fx_px / k[0, 0]  # one camera pixel in projector pixels (both at z = 0)
    margin = 0.5 * footprint + 1.0
    fu, fv = np.mod(uv[..., 0] + 0.5, cell_px), np.mod(uv[..., 1] + 0.5, cell_px)
    iu, iv = np.rint(uv[..., 0]).astype(int), np.rint(uv[..., 1]).astype(int)
    ok = (read_png(out / "mask0lit.png") == 255) & (iu >= 0) & (iu < projector.width_px) & (iv >= 0) & (iv < projector.height_px)
    ok &= (fu > margin) & (fu < cell_px - margin) & (fv > margin) & (fv < cell_px - margin)
    ref = pattern.phase_rad[np.clip(iv, 0, projector.height_px - 1), np.clip(iu, 0, projector.width_px - 1)]
    err = np.abs(np.angle(np.exp(1j * (decoded - ref))))[ok]
    print(f"{int(ok.sum())} cell-centre pixels: median |decoded - pattern phase| {np.median(err):.2e} rad, "
          f"90th percentile {np.percentile(err, 90):.2e}")
    assert ok.sum() > 500
    assert np.median(err) < 0.5


def test_render_saved_spec_reproduces_sample(reference: Path, tmp_path: Path) -> None:
    s = reference / "samples" / "000001"
    out = tmp_path / "rerender"
    synth("render", str(s / "scene.yaml"), "--config", str(reference / "config.yaml"), "--out", str(out))
    for name in BYTE_EXACT:
        assert digest(out / name) == digest(s / name), name


@pytest.mark.parametrize(
    "override, needle",
    [
        ("render.projector_sp=4", "render.projector_sp: unknown key; did you mean 'projector_spp'?"),
        ("render.ambient_spp=abc", "render.ambient_spp"),
        ("render.ambient_spp=0", "render.ambient_spp"),
        ("camera.sensor.auto_exposure_sync=vsync", "camera.sensor.auto_exposure_sync"),
        ("camera.sensor.exposure_s=-1", "camera.sensor.exposure_s"),
        ("pattern.scramble=permute_frnge", "did you mean 'permute_fringe'"),
        ("rig.baseline_m=0", "rig.baseline_m"),
        ("rig.resolution_scale=2", "rig.resolution_scale"),
        ("ppn.decoder=papr", "did you mean 'paper'"),
    ],
)
def test_bad_config_is_refused_before_rendering(override: str, needle: str, tmp_path: Path) -> None:
    out = tmp_path / "never"
    r = synth("generate", "--num", "1", "--out", str(out), "--set", override, check=False)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr, r.stderr
    assert not out.exists(), "nothing may be written for a bad config"


def test_bad_yaml_file(tmp_path: Path) -> None:
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("render:\n  projector_spp: [1, 2\n")
    r = synth("generate", "--config", str(cfg), "--num", "1", "--out", str(tmp_path / "o"), check=False)
    assert r.returncode == 2 and "not valid YAML" in r.stderr
    cfg.write_text("rendr:\n  projector_spp: 4\n")
    r = synth("generate", "--config", str(cfg), "--num", "1", "--out", str(tmp_path / "o"), check=False)
    assert r.returncode == 2 and "rendr: unknown key; did you mean 'render'?" in r.stderr
