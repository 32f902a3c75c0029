"""``synth fit`` (issue 23): fitting the simulator to a rig from captures.

* a round trip whose captures come from a small independent numpy camera written here (Poisson and
  Gaussian noise, fixed patterns, a known gamma, a known 3x3 mixing): a fault shared by the
  simulator and the fitter cannot cancel out;
* a round trip through ``synth fit simulate`` (real Mitsuba renders of the protocol, the camera
  stages) and ``synth fit`` with its closure;
* the closed forms the fitter relies on (a pixel's light fraction at an edge), the protocol files,
  the config overlays (``--set-file``, inline LUT rows), and every bad input as one line.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from synthtest import REPO, run_synth

from synth.config import load_config
from synth.errors import ConfigError

# ---------------------------------------------------------------------------------------------
# An independent camera: numpy only (no synth code), as a real rig would give the frames
# ---------------------------------------------------------------------------------------------

W, H = 192, 120  # the default rig at rig.resolution_scale 0.1
SCALE = ["rig.resolution_scale=0.1"]
TRUTH = {
    "gain_dn_per_e": 0.2, "dark_noise_e": 6.0, "black_level_dn": 32.0, "saturation_e": 16000.0,
    "dsnu_e": 2.0, "prnu_pct": 1.0, "dark_current_e_per_s": 10.0, "contrast_ratio": 800.0,
    "row_noise_e": 0.6, "column_noise_e": 0.4,
    # charge-conserving mixing: columns sum to 1
    "mixing": np.array([[0.95, 0.03, 0.01], [0.04, 0.94, 0.03], [0.01, 0.03, 0.96]]),
}


def srgb_eotf(d: np.ndarray) -> np.ndarray:
    return np.where(d <= 0.04045, d / 12.92, ((d + 0.055) / 1.055) ** 2.4)


#: the true response curves: power laws for R and G, the sRGB curve (not a power law) for B
CURVES = (lambda d: d**2.0, lambda d: d**2.3, srgb_eotf)


def _csv(name: str) -> np.ndarray:
    rows = [ln for ln in (REPO / "spectra" / f"{name}.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    return np.array([[float(x) for x in r.split(",")] for r in rows[1:]])


def channel_shares() -> np.ndarray:
    """[channel, primary]: each LED's light through the camera's QE (photon counting), columns summing to 1,
    integrated here with numpy from the shipped tables."""
    qe, spd = _csv("camera_qe_imx249_approx"), _csv("projector_led_approx")
    lam = qe[:, 0]
    w = np.array([[np.trapezoid(spd[:, 1 + k] * qe[:, 1 + c] * lam, lam) for k in range(3)] for c in range(3)])
    return w / w.sum(axis=0, keepdims=True)


class NumpyCamera:
    """EMVA 1288's linear camera: Poisson shot noise, PRNU and DSNU patterns (with row and column
    offsets), Gaussian read noise, clip at the full well, gain, black level, rounding; RGGB Bayer."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.prnu = 1.0 + TRUTH["prnu_pct"] / 100.0 * rng.standard_normal((H, W))
        self.dsnu = (TRUTH["dsnu_e"] * rng.standard_normal((H, W))
                     + TRUTH["row_noise_e"] * rng.standard_normal((H, 1))
                     + TRUTH["column_noise_e"] * rng.standard_normal((1, W)))
        self.site = np.zeros((H, W), int)
        self.site[0::2, 1::2] = 1
        self.site[1::2, 0::2] = 1
        self.site[1::2, 1::2] = 2

    def frame(self, rate_rgb: np.ndarray, t: float) -> np.ndarray:
        mean = np.take_along_axis(rate_rgb, self.site[..., None], axis=2)[..., 0] * t
        e = self.rng.poisson(mean + TRUTH["dark_current_e_per_s"] * t) * self.prnu + self.dsnu
        e = e + self.rng.normal(0.0, TRUTH["dark_noise_e"], e.shape)
        e = np.minimum(e, TRUTH["saturation_e"])
        return np.clip(np.rint(TRUTH["gain_dn_per_e"] * e + TRUTH["black_level_dn"]), 0, 4095).astype(np.uint16)


def numpy_captures(folder: Path, seed: int = 5) -> Path:
    """The protocol's dark, photon-transfer, grey-stack, saturation and response frames of a plane
    under the projector, from the numpy camera; writes captures.yaml (plain yaml) and the PNGs."""
    rng = np.random.default_rng(seed)
    cam = NumpyCamera(rng)
    v, u = np.mgrid[0:H, 0:W]
    falloff = 1.0 - 0.08 * (((u - W / 2) / W) ** 2 + ((v - H / 2) / H) ** 2)  # a smooth illumination fall-off
    mixed = TRUTH["mixing"] @ channel_shares()  # [channel, primary]
    b = 1.0 / TRUTH["contrast_ratio"]
    t_ref = 0.01
    # the primaries' strengths (LED power, reflectance, geometry): white's brightest channel at 80 % of the well
    alpha = np.array([1.0, 1.4, 0.8])
    alpha *= 0.8 * TRUTH["saturation_e"] / (t_ref * float((mixed @ alpha).max()))

    def rate(drive) -> np.ndarray:
        e = np.array([b + (1 - b) * CURVES[k](np.float64(drive[k])) for k in range(3)])
        return falloff[..., None] * (mixed @ (alpha * e))[None, None, :]

    caps = []
    (folder / "raw").mkdir(parents=True)

    def take(name: str, kind: str, light, t: float, **fields) -> None:
        img = cam.frame(np.zeros((H, W, 3)) if light is None else light, t)
        cv2.imwrite(str(folder / "raw" / f"{name}.png"), img)
        caps.append({"name": name, "kind": kind, "raw": f"raw/{name}.png", "exposure_s": t, **fields})

    for f in range(16):
        take(f"dark_ref_{f:02d}", "dark", None, t_ref, group="reference", frame=f)
    for f in range(4):
        take(f"dark_long_{f:02d}", "dark", None, 1.0, group="current", frame=f)
    for j in range(12):
        code = int(round(255 * (j / 11) ** (1 / 2.2)))
        d = (code / 255,) * 3
        for f in range(2):
            take(f"ptc_{j:02d}_{'ab'[f]}", "ptc", rate(d), t_ref, level=j, frame=f, drive=list(d), z_m=1.0)
    for f in range(16):
        take(f"prnu_{f:02d}", "prnu", rate((206 / 255,) * 3), t_ref, frame=f, z_m=1.0)
    for f in range(2):
        take(f"saturation_{f:02d}", "saturation", rate((1.0, 1.0, 1.0)), 4 * t_ref, frame=f, z_m=1.0)
    for k, p in enumerate("RGB"):
        for j in range(17):
            code = int(round(255 * j / 16))
            d = [0.0, 0.0, 0.0]
            d[k] = code / 255
            take(f"response_{p}_{code:03d}", "response", rate(d), t_ref, primary=p, level=code, drive=d, z_m=1.0)
    for p, d in (("W", (1.0, 1.0, 1.0)), ("K", (0.0, 0.0, 0.0))):
        for f in range(4):
            take(f"response_{p}_{f:02d}", "response", rate(d), t_ref, primary=p, frame=f, drive=list(d), z_m=1.0)
    spec = {"schema_version": 1, "camera": "left", "width_px": W, "height_px": H, "bayer_pattern": "RGGB",
            "bit_depth": 12, "projector_width_px": 1280, "projector_height_px": 720,
            "colour_cycle_s": 1 / 240, "captures": caps}
    (folder / "captures.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return folder


@pytest.fixture(scope="module")
def numpy_fit(tmp_path_factory):
    from synth.fit.captures import load_captures
    from synth.fit.engine import fit_captures

    folder = numpy_captures(tmp_path_factory.mktemp("numpy_rig") / "caps")
    cfg = load_config(None, SCALE)
    return folder, fit_captures(load_captures(folder), cfg)


def test_independent_numpy_camera_round_trip(numpy_fit):
    folder, out = numpy_fit
    e = out.estimates()
    val = {k: v["value"] for k, v in e.items() if v["fitted"]}
    # targets of issue 23; measured on this 192x120 frame at seeds 5, 6, 7: K <= 0.8 %, σ_d <= 1.1 %,
    # black <= 0.02 DN, DSNU <= 0.8 %, PRNU <= 1.0 %, gamma <= 0.09 %, crosstalk <= 3e-4, contrast <= 0.5 %
    assert val["camera.sensor.gain_dn_per_e"] == pytest.approx(TRUTH["gain_dn_per_e"], rel=0.02)
    assert val["camera.sensor.dark_noise_e"] == pytest.approx(TRUTH["dark_noise_e"], rel=0.05)
    assert val["camera.sensor.black_level_dn"] == pytest.approx(TRUTH["black_level_dn"], abs=0.5)
    assert val["camera.sensor.dsnu_e"] == pytest.approx(TRUTH["dsnu_e"], rel=0.10)
    assert val["camera.sensor.prnu_pct"] == pytest.approx(TRUTH["prnu_pct"], rel=0.10)
    # no target in the issue; 120 rows and 192 columns: measured within 13 % at seeds 5-7
    assert val["camera.sensor.row_noise_e"] == pytest.approx(TRUTH["row_noise_e"], rel=0.25)
    assert val["camera.sensor.column_noise_e"] == pytest.approx(TRUTH["column_noise_e"], rel=0.25)
    assert val["camera.sensor.saturation_e"] == pytest.approx(TRUTH["saturation_e"], rel=0.02)
    assert val["camera.sensor.dark_current_e_per_s"] == pytest.approx(TRUTH["dark_current_e_per_s"], rel=0.10)
    assert val["rig.projector.response.contrast_ratio"] == pytest.approx(TRUTH["contrast_ratio"], rel=0.10)
    np.testing.assert_allclose(val["camera.sensor.crosstalk_matrix"], TRUTH["mixing"], atol=0.005)
    g = val["rig.projector.response.gamma"]
    assert g[0] == pytest.approx(2.0, rel=0.01) and g[1] == pytest.approx(2.3, rel=0.01)
    # B follows the sRGB curve, not a power law: fitted.yaml takes the measured LUT
    assert out.overlay["rig.projector.response.model"] == "lut"
    rows = np.asarray(out.overlay["rig.projector.response.lut"])
    d = np.linspace(0, 1, 256)
    rms = np.sqrt(np.mean([(np.interp(d, rows[:, 0], rows[:, 1 + k]) - CURVES[k](d)) ** 2 for k in range(3)]))
    assert rms <= 0.005
    # what the captures cannot give is left out, with the reason, never filled with a default
    for key in ("camera.optics.vignetting", "camera.optics.focus_distance_m", "rig.projector.optics.f_number"):
        assert not e[key]["fitted"] and "no" in e[key]["reason"] and key not in out.overlay


def test_fitted_overlay_is_a_config_overlay(numpy_fit, tmp_path):
    from synth.fit.report import overlay_yaml

    _, out = numpy_fit
    path = tmp_path / "fitted.yaml"
    path.write_text(overlay_yaml(out.overlay, ["test"]))
    cfg = load_config(None, SCALE, [path])
    assert cfg.camera.sensor.gain_dn_per_e == pytest.approx(out.overlay["camera.sensor.gain_dn_per_e"])
    assert cfg.rig.projector.response.model == "lut" and cfg.camera.sensor.crosstalk is None
    r = run_synth("generate", "--set", "rig.resolution_scale=0.1", "--set-file", str(path), "--num", "1",
                  "--out", str(tmp_path / "ds"), "--dry-run")
    assert "plan: 1 samples" in r.stdout


# ---------------------------------------------------------------------------------------------
# Bad input: one line naming the capture and what is missing
# ---------------------------------------------------------------------------------------------


def _edited(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    spec = yaml.safe_load((dst / "captures.yaml").read_text())
    edit(spec, dst)
    (dst / "captures.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    return dst


def _fit_error(folder: Path) -> str:
    from synth.fit.captures import load_captures
    from synth.fit.engine import fit_captures

    with pytest.raises(ConfigError) as exc:
        fit_captures(load_captures(folder), load_config(None, SCALE))
    return str(exc.value)


def test_bad_captures_are_one_line_errors_naming_the_capture(numpy_fit, tmp_path):
    src, _ = numpy_fit

    def drop_primary_b(spec, d):
        spec["captures"] = [c for c in spec["captures"] if c.get("primary") != "B"]

    assert "missing primary B" in _fit_error(_edited(src, tmp_path / "noB", drop_primary_b))

    def saturate(spec, d):
        c = next(c for c in spec["captures"] if c["name"] == "response_G_255")
        img = cv2.imread(str(d / c["raw"]), cv2.IMREAD_UNCHANGED)
        img[:] = 4095
        cv2.imwrite(str(d / c["raw"]), img)

    msg = _fit_error(_edited(src, tmp_path / "sat", saturate))
    assert "response_G_255" in msg and "saturated" in msg

    def wrong_size(spec, d):
        c = spec["captures"][20]
        cv2.imwrite(str(d / c["raw"]), np.zeros((60, 96), np.uint16))

    msg = _fit_error(_edited(src, tmp_path / "size", wrong_size))
    assert spec_name(src, 20) in msg and "96x60" in msg

    def corrupt(spec, d):
        c = spec["captures"][3]
        (d / c["raw"]).write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 40)

    msg = _fit_error(_edited(src, tmp_path / "corrupt", corrupt))
    assert spec_name(src, 3) in msg and "corrupt" in msg

    def missing(spec, d):
        (d / spec["captures"][1]["raw"]).unlink()

    msg = _fit_error(_edited(src, tmp_path / "missing", missing))
    assert spec_name(src, 1) in msg and "no such" in msg

    def few_levels(spec, d):
        spec["captures"] = [c for c in spec["captures"] if c["kind"] != "ptc" or c["level"] < 6]

    assert "at least 10 grey levels" in _fit_error(_edited(src, tmp_path / "few", few_levels))

    def template(spec, d):
        spec["captures"][0]["raw"] = None

    assert f"capture {spec_name(src, 0)}: no raw file given" in _fit_error(_edited(src, tmp_path / "tmpl", template))


def spec_name(folder: Path, i: int) -> str:
    return yaml.safe_load((folder / "captures.yaml").read_text())["captures"][i]["name"]


def test_fit_cli_errors_are_one_line_and_out_inside_input_is_refused(numpy_fit, tmp_path):
    src, _ = numpy_fit
    r = run_synth("fit", str(src), "--out", str(src / "fit"), check=False)
    assert r.returncode == 2 and "lies inside the input" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_synth("fit", str(tmp_path / "nothing"), "--out", str(tmp_path / "o"), check=False)
    assert r.returncode == 2 and "no such folder" in r.stderr and "Traceback" not in r.stderr
    bad = _edited(src, tmp_path / "noB", lambda spec, d: spec.update(
        captures=[c for c in spec["captures"] if c.get("primary") != "B"]))
    r = run_synth("fit", str(bad), "--out", str(tmp_path / "o2"), "--set", "rig.resolution_scale=0.1",
                  "--no-closure", check=False)
    assert r.returncode == 2 and "missing primary B" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o2").exists()


def test_fit_cli_writes_the_outputs(numpy_fit, tmp_path):
    src, _ = numpy_fit
    out = tmp_path / "fit"
    r = run_synth("fit", str(src), "--out", str(out), "--set", "rig.resolution_scale=0.1", "--no-closure", "--quiet")
    data = json.loads((out / "fit.json").read_text())
    for key, e in data["estimates"].items():
        assert set(e) >= {"value", "uncertainty", "residual", "fitted", "reason"}, key
    assert data["left_out"]["camera.optics.f_number"].startswith("no ")
    text = (out / "report.md").read_text()
    assert "## Not fitted" in text and "camera.optics.f_number" in text and "plots/photon_transfer.png" in text
    assert (out / "plots" / "photon_transfer.png").is_file() and (out / "plots" / "response.png").is_file()
    assert "not fitted" in r.stdout


# ---------------------------------------------------------------------------------------------
# Closed forms the fitter relies on
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle_deg", [0.0, 5.0, 30.0])
def test_light_fraction_is_the_area_of_the_pixel_on_the_light_side(angle_deg):
    from synth.fit.lens import light_fraction

    a = math.radians(angle_deg)
    s = np.linspace(-1.2, 1.2, 49)
    # brute force: 400 x 400 points of the unit pixel
    g = (np.arange(400) + 0.5) / 400 - 0.5
    xx, yy = np.meshgrid(g, g)
    proj = (xx * math.cos(a) + yy * math.sin(a)).ravel()
    brute = np.array([np.mean(si + proj < 0) for si in s])
    np.testing.assert_allclose(light_fraction(s, a), brute, atol=3e-3)  # the grid's own error: 1/400 per edge


def test_edge_spread_of_a_box_kernel_is_the_shifted_average():
    from synth.fit.lens import edge_spread, light_fraction

    a = math.radians(5.0)
    s = np.linspace(-3, 3, 61)
    k = np.zeros((3, 3))
    k[1, 0] = k[1, 2] = 0.5  # half a pixel's light one column left, half one right
    expected = 0.5 * (light_fraction(s + math.cos(a), a) + light_fraction(s - math.cos(a), a))
    np.testing.assert_allclose(edge_spread(s, k, a), expected, atol=1e-12)


@pytest.mark.parametrize(("z_m", "offset"), [(0.45, (0.0, 0.0)), (0.75, (0.0, 0.0)), (0.45, (0.3, 0.25))])
def test_the_fits_edge_spread_is_the_camera_stage_on_an_ideal_edge(z_m, offset):
    """The lens fit's model of a straight edge (site_spread) against the camera stage itself
    (optical_image) on the ideal pixel-integrated edge: at an f-number off blur_f_number_ref (the
    aberration blur scales as N^-p), with axial colour and a blur growing with the field (off axis
    the stage blends the axis and corner PSFs per pixel). Distortion, lateral colour and the
    relative illumination are off (they move or scale the edge, which the fit solves per depth)."""
    from synth.camera.optics import optical_image, optics_plan
    from synth.fit.blocks import FitContext
    from synth.fit.lens import field_weights, light_fraction, site_spread
    from synth.rig.geometry import build_rig

    cfg = load_config(None, ["rig.resolution_scale=0.2", "camera.optics.distortion=[0,0,0,0]",
                             "camera.optics.lateral_ca_ppm=[0,0,0]", "camera.optics.natural_vignetting=false",
                             "camera.optics.vignetting=0", "camera.optics.blur_sigma_px=2.0",
                             "camera.optics.f_number=2.8", "camera.optics.blur_aperture_exponent=1.0",
                             "camera.optics.blur_field_growth=2.0", "camera.optics.axial_ca_um=[30,0,-30]"])
    rig = build_rig(cfg.rig, cfg.pattern.width_px, cfg.pattern.height_px)
    cam, o = rig.left, cfg.camera.optics
    plan = optics_plan(cam, o, cfg.rig.camera_qe)
    a = math.radians(5.0)
    u0, v0 = cam.cx_px + offset[0] * cam.width_px, cam.cy_px + offset[1] * cam.height_px
    v, u = np.mgrid[0:cam.height_px, 0:cam.width_px].astype(np.float64)
    s = (u - u0) * math.cos(a) + (v - v0) * math.sin(a)
    ideal = np.repeat(light_fraction(s, a)[..., None], 3, axis=2).astype(np.float32)
    out = optical_image(ideal, plan, np.full(s.shape, z_m, np.float32))
    rows, cols = np.nonzero((np.abs(u - u0) < 20) & (np.abs(v - v0) < 20))
    ctx = FitContext(cfg, rig, None)
    fw = field_weights(ctx, rows, cols)
    assert fw is not None and (fw.max() > 0.1 if offset != (0.0, 0.0) else fw.max() < 0.01)
    for c in range(3):
        cw = np.eye(3)[c]
        model = site_spread(ctx, s[rows, cols], a, fw, (o.blur_sigma_px, o.f_number, o.focus_distance_m), z_m, cw)
        # float32 filtering against float64 sums; a blur of the wrong width is off by > 1e-2
        np.testing.assert_allclose(model, out[rows, cols, c], atol=2e-4, err_msg=f"channel {c}")


@pytest.mark.parametrize("delta_px", [-0.04, 0.0, 0.03])
def test_the_lens_fit_refines_the_edge_position_to_first_order(delta_px):
    """The per-depth levels solve the edge's small shift from the erf position with the spread's
    slope: an edge moved by δ from where the sites' distances put it gives back δ (its first order
    error is δ² times the spread's curvature, ~1e-4 px here), and no residual beyond that."""
    from synth.fit.lens import _depth_residual, edge_spread

    a = math.radians(5.0)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(-20, 20, 2000), rng.uniform(-20, 20, 2000)
    s = u * math.cos(a) + v * math.sin(a)
    g = np.exp(-0.5 * (np.arange(-4, 5) / 1.2) ** 2)
    k = np.outer(g, g) / np.outer(g, g).sum()
    light, dark = 3000.0 + 4.0 * u, 400.0 - 1.0 * v  # a gradient on each side
    y = dark + (light - dark) * edge_spread(s - delta_px, k, a)
    h = 0.02
    slope = (edge_spread(s + h, k, a) - edge_spread(s - h, k, a)) / (2 * h)
    res, coef = _depth_residual(s, u, v, y, np.ones_like(y), edge_spread(s, k, a), slope)
    assert -coef[6] / (coef[0] - coef[1]) == pytest.approx(delta_px, abs=2e-4)
    assert np.sqrt(np.mean(res**2)) < 0.05 * 2600 * delta_px**2 + 1e-6
    # without the slope the same edge leaves a residual of the shift's size
    res0, _ = _depth_residual(s, u, v, y, np.ones_like(y), edge_spread(s, k, a))
    assert delta_px == 0.0 or np.sqrt(np.mean(res0**2)) > 10 * np.sqrt(np.mean(res**2))


# ---------------------------------------------------------------------------------------------
# The protocol, the overlays
# ---------------------------------------------------------------------------------------------


def test_protocol_lists_the_issue_minimums_and_its_displays_hold_the_drive(tmp_path):
    out = tmp_path / "proto"
    run_synth("fit", "protocol", "--out", str(out))
    spec = yaml.safe_load((out / "captures.yaml").read_text())
    caps = spec["captures"]
    for p in "RGB":
        assert len({c["level"] for c in caps if c.get("primary") == p}) >= 16
    assert len({c["level"] for c in caps if c["kind"] == "ptc"}) >= 10
    assert len({c["z_m"] for c in caps if c["kind"] == "edge"}) >= 4
    assert all(c["raw"] is None and c["exposure_s"] is None for c in caps if c["kind"] != "dark")
    for c in caps:
        if c.get("display") and c.get("drive") and c["kind"] != "edge":
            img = cv2.cvtColor(cv2.imread(str(out / "displays" / c["display"])), cv2.COLOR_BGR2RGB)
            np.testing.assert_array_equal(img[0, 0], np.round(np.asarray(c["drive"]) * 255).astype(np.uint8))
    fr = cv2.imread(str(out / "displays" / "fringe_a250_s2.png"))[0, :, 1].astype(float) / 255
    x = np.arange(fr.size)
    expected = 0.25 + 0.2 * np.cos(2 * np.pi * (x + 0.5) / 8 - 2 * np.pi * 2 / 8)
    np.testing.assert_allclose(fr, expected, atol=0.5 / 255 + 1e-9)
    assert (out / "displays" / "card_slanted_edge_a4_300dpi.png").is_file()


def test_inline_lut_rows_drive_the_projector():
    from synth.rig.projector import ProjectorResponseConfig, drive_to_emission, emission_to_drive

    rows = ((0, 0, 0, 0), (0.5, 0.2, 0.25, 0.3), (1, 1, 1, 1))
    c = ProjectorResponseConfig(model="lut", lut=rows, contrast_ratio=1e30)
    out = drive_to_emission(np.array([[0.25, 0.5, 0.75]]), c)
    np.testing.assert_allclose(out[0], [0.1, 0.25, 0.65], atol=1e-6)  # linear between the rows
    np.testing.assert_allclose(emission_to_drive(np.array([0.2, 0.25, 0.3]), c), 0.5, atol=1e-9)
    with pytest.raises(ValueError, match="rise monotonically"):
        ProjectorResponseConfig(model="lut", lut=((0, 0, 0, 0), (1, 1, 1, 0.9)))


# ---------------------------------------------------------------------------------------------
# The round trip through the simulator (real renders) and the closure
# ---------------------------------------------------------------------------------------------


@pytest.mark.render
def test_simulated_round_trip_and_closure(tmp_path):
    sim, fit = tmp_path / "sim", tmp_path / "fit"
    scale = ["--set", "rig.resolution_scale=0.2"]
    run_synth("fit", "simulate", "--seed", "3", "--out", str(sim), "--quiet", *scale)
    truth = yaml.safe_load((sim / "truth.yaml").read_text())
    spec = yaml.safe_load((sim / "captures.yaml").read_text())
    assert {c["kind"] for c in spec["captures"]} == {"dark", "ptc", "prnu", "saturation", "response", "flat", "edge",
                                                      "fringe"}
    raw = cv2.imread(str(sim / spec["captures"][0]["raw"]), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw.shape == (240, 384)
    run_synth("fit", str(sim), "--out", str(fit), "--quiet")
    data = json.loads((fit / "fit.json").read_text())
    rt = data["round_trip"]
    # every parameter the fit reports as fitted meets its target (measured at seed 3, 384x240: see
    # the report's round-trip table; the >= 5-seed figures are the `fit` section of the bench)
    for key, r in rt.items():
        if r["fitted"] and r["target"] is not None:
            assert r["error"] <= r["target"], (key, r)
    for key in ("camera.sensor.gain_dn_per_e", "camera.sensor.dark_noise_e", "camera.sensor.black_level_dn",
                "camera.sensor.dsnu_e", "camera.sensor.prnu_pct", "camera.sensor.crosstalk_matrix",
                "rig.projector.response.gamma", "rig.projector.response.contrast_ratio", "camera.optics.vignetting"):
        assert rt[key]["fitted"], key
    assert set(rt) - set(truth) == {"rig.projector.response.lut"}  # scored against the true gamma curves
    # the closure: the fitted parameters reproduce the statistics of the captures
    clos = data["closure"]
    assert clos["sensor"]["residuals"]["ptc_variance_rms_rel"] < 0.05
    assert max(v for k, v in clos["response"]["residuals"].items() if k.startswith("curve_")) < 0.005
    fitted = load_config(sim / "config.yaml", [], [fit / "fitted.yaml"])
    assert fitted.camera.sensor.gain_dn_per_e == pytest.approx(truth["camera.sensor.gain_dn_per_e"], rel=0.02)
