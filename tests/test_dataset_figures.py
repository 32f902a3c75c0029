"""The figures the tools print about a dataset or a run, against references written here: the stats
warning's thresholds and remedies (GT files with known disparities), the preview's
ambient/projector ratio with a sensor gain (the closed form of the sensor's signal) and the exit
status of a command that hits an OS error (a real one: stdout on /dev/full, which fails as root
too)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from synthtest import REPO

from synth.cli import error_line, main
from synth.errors import ConfigError, InputFileError

# --------------------------------------------------------------------------------------------
# synth stats: the warning beyond a network's disparity range
# --------------------------------------------------------------------------------------------


def fake_dataset(root: Path, disparities: list[np.ndarray]) -> Path:
    """Sample folders holding only what ``synth stats`` reads: disp0.pfm (the given values),
    scene.yaml and meta.json."""
    from synth.io import write_pfm
    from synth.scene.analytic import plane_scene
    from synth.scene.spec import save_scene

    for i, d in enumerate(disparities):
        f = root / "samples" / f"{i:06d}"
        f.mkdir(parents=True)
        write_pfm(f / "disp0.pfm", np.asarray(d, np.float32).reshape(2, -1))
        save_scene(plane_scene(1.0), f / "scene.yaml")
        (f / "meta.json").write_text("{}")
    return root


def _stats_warnings(root: Path, capsys, *extra: str) -> list[str]:
    assert main(["stats", str(root), "--json", *extra]) == 0
    out = json.loads(capsys.readouterr().out)
    return out["warnings"]


def test_stats_warns_only_beyond_the_range(tmp_path, capsys):
    at = fake_dataset(tmp_path / "at", [np.r_[np.full(9, 50.0), 192.0], np.full(10, 120.0)])
    assert _stats_warnings(at, capsys) == []  # 192 px reaches the range, it does not exceed it
    over = fake_dataset(tmp_path / "over", [np.r_[np.full(9, 50.0), 192.5], np.full(10, 120.0)])
    (warning,) = _stats_warnings(over, capsys)
    assert "reaches 192 px" in warning or "reaches 193 px" in warning
    # a range of the user's: the same rule
    assert _stats_warnings(at, capsys, "--network-max-disp", "192.0") == []
    assert _stats_warnings(at, capsys, "--network-max-disp", "120") != []
    assert _stats_warnings(over, capsys, "--network-max-disp", "192.5") == []


def test_share_beyond_the_range_counts_every_pixel_from_the_first_disparity_out_of_it(tmp_path):
    from synth.dataset.disparity_stats import disparity_warning, gt_histograms

    d = np.r_[np.full(40, 50.0), np.full(10, 150.7), np.full(10, 151.2), np.full(10, 191.5), np.full(10, 192.0),
              np.full(10, 192.5), np.full(10, 300.0)]
    root = fake_dataset(tmp_path / "ds", [d[:50], d[50:]])
    for limit in (192.0, 150.5, 191.0):
        hist = gt_histograms(root, limit)
        # 1 px bins: a network that searches up to `limit` px misses every pixel from ceil(limit) on
        ref = float(np.mean(d >= math.ceil(limit)))
        assert hist["disparity_px"]["fraction_above_network_max"] == pytest.approx(ref), limit
        text = disparity_warning(hist, limit)
        assert f"about {100 * ref:.0f} % of the pixels beyond {limit:g} px" in text, text
    # the warning asked for another range than the histogram's: from the display bins
    small = np.r_[np.arange(16) + 0.5, np.full(4, 10.25)]
    hist = gt_histograms(fake_dataset(tmp_path / "small", [small]), 192.0)
    assert hist["disparity_px"]["edges"] == [float(e) for e in range(17)]  # 1 px display bins here
    text = disparity_warning(hist, 10.0)
    assert f"about {100 * np.mean(small >= 10):.0f} % of the pixels beyond 10 px" in text, text


def test_text_histogram_flags_the_bin_that_holds_the_limit(tmp_path):
    from synth.dataset.disparity_stats import format_histogram, gt_histograms

    small = np.r_[np.arange(16) + 0.5, np.full(4, 10.25)]
    h = gt_histograms(fake_dataset(tmp_path / "small", [small]), 192.0)["disparity_px"]
    for limit, lo in ((10.0, 10), (10.5, 10), (11.0, 11), (0.0, 0)):
        flagged = [ln for ln in format_histogram(h, "d", marker=limit).splitlines() if ln.endswith("<- beyond")]
        assert len(flagged) == 1 and flagged[0].lstrip().startswith(f"[{lo:8.0f},"), (limit, flagged)


@pytest.mark.parametrize("top", [250.0, 676.0, 193.0, 383.5])
def test_warning_remedies_fit_the_range(tmp_path, top):
    """The suggested ``--scale`` is the largest two-decimal factor that brings the largest
    disparity within the range; the suggested IGEV ``--max_disp`` is the smallest multiple of 32
    that holds it."""
    from synth.dataset.disparity_stats import disparity_warning, gt_histograms

    d = np.r_[np.linspace(60.0, top - 1, 99), top]
    hist = gt_histograms(fake_dataset(tmp_path / "ds", [d]), 192.0)
    text = disparity_warning(hist)
    scale = float(text.split("--scale ")[1].split()[0])
    best = max(k / 100 for k in range(1, 101) if (k / 100) * top <= 192.0)
    assert scale == pytest.approx(best), text
    ndisp = int(text.split("--max_disp ")[1].rstrip(")"))
    assert ndisp == min(m for m in range(32, 2048, 32) if m >= top), text
    p99 = float(text.split("99th percentile ")[1].split()[0])
    assert abs(p99 - np.percentile(d, 99)) <= 1.0  # 1 px bins
    assert f"reaches {top:.0f} px" in text


# --------------------------------------------------------------------------------------------
# synth preview: the ambient/projector ratio of a variant
# --------------------------------------------------------------------------------------------


def _fake_sample(folder: Path, ratio: float, sensor: dict) -> Path:
    from synth.scene.analytic import plane_scene
    from synth.scene.spec import save_scene

    folder.mkdir(parents=True)
    spec = plane_scene(1.0)
    spec = spec.model_copy(update={"ambient": spec.ambient.model_copy(update={"ratio_to_projector": ratio})})
    save_scene(spec, folder / "scene.yaml")
    (folder / "meta.json").write_text(json.dumps({"config": {"camera": {"sensor": sensor}}}))
    return folder


@pytest.mark.parametrize("level, gain", [(3.0, 0.5), (1.0, 4.0), (2.5, 1.0), (0.2, 0.25)])
def test_preview_ratio_scales_with_the_ambient_level_over_the_projector_gain(tmp_path, level, gain):
    """The sensor integrates ``projector_gain · P + ambient_level · A``: a scene whose ambient
    pass is r times its projector pass at the reference point shows ambient/projector
    r · level / gain."""
    from synth.dataset.preview import describe, sample_summary

    r = 0.2
    folder = _fake_sample(tmp_path / "000000", r, {"ambient_level": level, "projector_gain": gain})
    s = sample_summary(folder)
    assert s["ambient_ratio"] == pytest.approx(r * level / gain)
    assert s["ambient_ratio_scene"] == pytest.approx(r)
    line = [t for t in describe(s) if t.startswith("ambient/projector")][0]
    assert line.startswith(f"ambient/projector {r * level / gain:.3g}")
    if (level, gain) != (1.0, 1.0):
        assert f"ambient_level {level:g} / projector_gain {gain:g}" in line
    # the scene's own ratio when the sensor keeps the render's levels
    plain = sample_summary(_fake_sample(tmp_path / "000001", r, {}))
    assert plain["ambient_ratio"] == pytest.approx(r)


# --------------------------------------------------------------------------------------------
# The CLI: an OS error is one line and exit status 1
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("buffered", [True, False])
def test_an_os_error_in_a_command_is_one_line_and_exit_status_1(tmp_path, buffered):
    """A real OS error, also as root: the command's report goes to /dev/full (ENOSPC). Buffered
    (a user's shell) the write fails at the flush after the command; unbuffered, in its print."""
    cfg = tmp_path / "small.yaml"
    cfg.write_text(yaml.safe_dump({"width_px": 256, "height_px": 160}))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env["PYTHONPATH"] = str(REPO)
    if not buffered:
        env["PYTHONUNBUFFERED"] = "1"
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "synth.cli", "pattern", "--config", str(cfg), "--max-disp", "64",
                            "--out", str(tmp_path / "p")], stdout=full, stderr=subprocess.PIPE, text=True, env=env,
                           timeout=600)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 1, r.stderr
    assert lines == ["synth pattern: error: No space left on device (ENOSPC)"], r.stderr


def test_error_line_names_the_files_of_an_os_error():
    import errno

    line, code = error_line("export", FileNotFoundError(errno.ENOENT, "No such file or directory", "/d/x.png"))
    assert (line, code) == ("synth export: error: /d/x.png: No such file or directory (ENOENT)", 1)
    line, code = error_line("sweep", OSError(errno.EXDEV, "Invalid cross-device link", "/a/tmp", None, "/b/out"))
    assert (line, code) == ("synth sweep: error: /a/tmp /b/out: Invalid cross-device link (EXDEV)", 1)
    line, code = error_line("stats", PermissionError(errno.EACCES, "Permission denied"))
    assert (line, code) == ("synth stats: error: Permission denied (EACCES)", 1)
    # user errors keep their own status; anything else is a bug, said as such
    assert error_line("generate", ConfigError("seed: must be >= 0"))[1] == 2
    assert error_line("check", InputFileError("x: bad"))[1] == 2
    line, code = error_line("train", ValueError("boom"))
    assert code == 1 and line.startswith("synth train: internal error: ValueError: boom")
