"""A new user's first hour (the defects of the issue, each as behaviour): shipped configs work in
every command, help and messages say what they mean, exports never mix, resumed runs are the
same runs, Ctrl-C stops at once, ``make`` needs neither root nor network where the libraries
are there, and ``synth preview`` / ``synth stats`` show the data.

The data is the session's tiny real dataset (``tiny_world`` in conftest.py: 3 samples, one per
split); tests that change it work on copies."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from synthtest import REPO, kill_group, paused_generate, wait_paused

from synth.cli import main

pytestmark = pytest.mark.render


@pytest.fixture()
def ds_copy(tiny_world, tmp_path) -> Path:
    dst = tmp_path / "ds"
    shutil.copytree(tiny_world["ds"], dst, symlinks=True)
    return dst


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ---------------------------------------------------------------------------------------------
# 1. pattern takes every shipped config; 7. help and messages
# ---------------------------------------------------------------------------------------------


GENERATE_CONFIGS = sorted(p for p in (REPO / "render_configs").glob("*.yaml") if not p.name.startswith("sweep_"))


@pytest.mark.parametrize("path", GENERATE_CONFIGS, ids=[p.name for p in GENERATE_CONFIGS])
def test_pattern_reads_every_shipped_config(path: Path) -> None:
    from synth.commands.pattern import load_pattern_config
    from synth.config import load_config

    cfg = load_config(path)
    pattern, response = load_pattern_config(path)
    assert pattern == cfg.pattern and response == cfg.rig.projector.response


def test_pattern_cli_with_the_paper_preset(tmp_path, capsys) -> None:
    out = tmp_path / "p"
    assert main(["pattern", "--config", str(REPO / "render_configs" / "paper.yaml"), "--out", str(out),
                 "--max-disp", "16"]) == 0
    # the pattern files, and the marker that lets a later `synth pattern` (and nothing else) replace them
    assert sorted(p.name for p in out.iterdir()) == [".synth-output.json", "pattern.png", "pattern.yaml",
                                                     "pattern_phase.exr", "pattern_phase.npy"]


def _all_help() -> dict[str, str]:
    from synth.cli import build_parser, command_names

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return {name: sub.choices[name].format_help() for name in command_names()}


def test_help_shows_each_default_once_and_no_none_or_escapes() -> None:
    for name, text in _all_help().items():
        assert "(default: None)" not in text, name
        assert "%%" not in text, name
        flat = " ".join(text.split())
        # one option's help never names its default twice ("default: x ... (default: x)")
        for m in re.finditer(r"\(default: [^)]*\)", flat):
            before = flat[max(0, m.start() - 200):m.start()]
            last_opt = before.rfind(" --")
            assert "default" not in before[last_opt:].lower(), (name, flat[max(0, m.start() - 120):m.end()])
    assert "(default: val)" in _all_help()["eval"]  # real defaults are still shown


def test_set_errors_name_the_override_not_the_file(tmp_path, capsys) -> None:
    cfg = REPO / "render_configs" / "default.yaml"
    assert main(["generate", "--config", str(cfg), "--num", "1", "--out", str(tmp_path / "o"), "--dry-run",
                 "--set", "render.projector_sp=4"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("synth generate: error: --set render.projector_sp=4 (over "), line
    assert "did you mean 'projector_spp'" in line
    bad = tmp_path / "bad.yaml"
    bad.write_text("rendr: {}\n")
    assert main(["generate", "--config", str(bad), "--num", "1", "--out", str(tmp_path / "o"), "--dry-run",
                 "--set", "seed=1"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"synth generate: error: {bad}: rendr: unknown key"), line  # the file's own error


def test_a_nested_key_at_the_wrong_level_is_named_with_its_path(tmp_path, capsys) -> None:
    assert main(["generate", "--num", "1", "--out", str(tmp_path / "o"), "--dry-run", "--set", "sensor.exposure_s=0.01"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "sensor: unknown key; did you mean 'camera.sensor'?" in line, line


def test_an_internal_error_is_one_line_with_a_hint_and_debug_shows_it(monkeypatch, tmp_path, capsys) -> None:
    import synth.commands.stats as stats_cmd

    def broken(args):
        raise KeyError("a bug")

    monkeypatch.setattr(stats_cmd, "run", broken)
    assert main(["stats", str(tmp_path)]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("synth stats: internal error: KeyError") and "SYNTH_DEBUG=1" in line
    monkeypatch.setenv("SYNTH_DEBUG", "1")
    with pytest.raises(KeyError):
        main(["stats", str(tmp_path)])


def test_small_datasets_have_every_split() -> None:
    """A 4-sample demo (make demo) has train, val and test samples, for any seed; the blocks keep
    their exact ratios."""
    from synth.dataset.writer import SPLITS, split_of

    for seed in range(40):
        for n in (3, 4):
            got = {split_of(seed, i) for i in range(n)}
            assert got == set(SPLITS), (seed, n, got)
        block = [split_of(seed, i) for i in range(10, 20)]
        assert [block.count(s) for s in SPLITS] == [6, 2, 2]


# ---------------------------------------------------------------------------------------------
# 8. generate --resume reads the dataset's own config; the summary gives the data's range
# ---------------------------------------------------------------------------------------------


def test_resume_and_its_dry_run_use_the_datasets_config(ds_copy, capsys) -> None:
    assert main(["generate", "--resume", "--out", str(ds_copy), "--num", "3", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert f"config: {ds_copy / 'config.yaml'}" in out and "(96x60 px" in out, out
    assert main(["generate", "--resume", "--out", str(ds_copy), "--num", "3", "--workers", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    ranges = [r["disparity_range_px"] for r in json.loads((ds_copy / "manifest.json").read_text())["samples"]]
    lo, hi = min(r[0] for r in ranges), max(r[1] for r in ranges)
    assert f"disparity in the data {lo:.0f}-{hi:.0f} px" in out, out
    # without --resume the built-in defaults (1920x1200 based) would be refused, with a hint; a
    # config other than the dataset's is bad input (exit 2), and the line names the keys that differ
    assert main(["generate", "--resume", "--config", str(REPO / "render_configs" / "paper.yaml"), "--out", str(ds_copy),
                 "--num", "3", "--dry-run"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "the config differs from the dataset's in" in line and "rig.resolution_scale: 1.0 in this run, 0.05" in line


# ---------------------------------------------------------------------------------------------
# 3. export never mixes datasets or leaves half a tree; --scale keeps the disparity exact
# ---------------------------------------------------------------------------------------------


def listing(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): (os.readlink(p) if p.is_symlink() else p.read_bytes().hex()[:64])
            for p in sorted(root.rglob("*")) if not p.is_dir()}


def test_export_replaces_its_own_and_refuses_another_dataset(tiny_world, tmp_path, capsys) -> None:
    ds, out = tiny_world["ds"], tmp_path / "sf"
    assert main(["export", str(ds), "--out", str(out)]) == 0
    (out / "stale.txt").write_text("from an earlier export")
    assert main(["export", str(ds), "--out", str(out)]) == 0
    assert not (out / "stale.txt").exists(), "a re-export replaces the tree whole"
    before = listing(out)
    other = tmp_path / "other"
    shutil.copytree(ds, other, symlinks=True)
    capsys.readouterr()
    assert main(["export", str(other), "--out", str(out)]) == 2
    assert "an export of another dataset" in one_error_line(capsys.readouterr().err)
    assert listing(out) == before, "a refused export touches nothing"
    assert main(["export", str(other), "--out", str(out), "--force"]) == 0
    assert json.loads((out / "export.json").read_text())["dataset"] == str(other.resolve())


def test_a_failed_export_leaves_nothing(tiny_world, tmp_path, monkeypatch, capsys) -> None:
    import errno

    import synth.train.export as export

    real, calls = export._place, []

    def fail_later(src, dst, copy):
        calls.append(dst)
        if len(calls) == 5:
            raise OSError(errno.ENOSPC, "No space left on device", str(dst))
        return real(src, dst, copy)

    monkeypatch.setattr(export, "_place", fail_later)
    out = tmp_path / "deep" / "sf"
    assert main(["export", str(tiny_world["ds"]), "--out", str(out)]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device (ENOSPC)" in line and str(out) in line
    assert not (tmp_path / "deep").exists(), "neither the tree, its temporary nor the parents made for it remain"


def test_export_scale_takes_the_nearest_source_disparity_times_the_width_ratio(tmp_path) -> None:
    from synth.io import read_pfm, read_png, write_pfm, write_png_u8

    # 40x36 px (a view must keep 16 px a side after --scale and --crop, so no longer 8x6), and the
    # meta.json every sample has (export refuses a sample without one)
    root = tmp_path / "ds"
    (root / "splits").mkdir(parents=True)
    s = root / "samples" / "000000"
    s.mkdir(parents=True)
    (s / "meta.json").write_text(json.dumps({"rig": {"width_px": 40, "height_px": 36}}))
    ramp = np.tile(np.arange(40, dtype=np.float32) + 100.0, (36, 1))  # d(x) = 100 + x px
    ramp[1, 1] = np.inf
    for v in (0, 1):
        write_png_u8(s / f"im{v}.png", np.full((36, 40, 3), 77, np.uint8))
        write_pfm(s / f"disp{v}.pfm", ramp)
    (root / "splits" / "train.txt").write_text("samples/000000/im0.png samples/000000/im1.png samples/000000/disp0.pfm\n")
    for name in ("val", "test"):
        (root / "splits" / f"{name}.txt").write_text("")
    out = tmp_path / "sf"
    assert main(["export", str(root), "--out", str(out), "--scale", "0.5"]) == 0
    base = out / "FlyingThings3D"
    d = read_pfm(base / "disparity/TRAIN/A/000000/left/0000.pfm")
    im = read_png(base / "frames_finalpass/TRAIN/A/000000/left/0000.png")
    assert d.shape == (18, 20) and im.shape == (18, 20, 3) and np.all(im == 77)
    # the centre of output pixel x' lies at source x = 2x' + 1 -> source column 2x' + 1 (no
    # blending across pixels), times the width ratio 0.5; the +inf at source (1, 1) stays
    want = (101.0 + 2 * np.arange(20)) * 0.5
    assert np.isinf(d[0, 0]) and np.array_equal(d[0, 1:], want[1:].astype(np.float32))
    assert np.array_equal(d[1:], np.tile(want, (17, 1)).astype(np.float32))
    assert main(["export", str(root), "--out", str(out), "--scale", "0.5", "--crop", "16", "16"]) == 0
    d = read_pfm(base / "disparity/TRAIN/A/000000/left/0000.pfm")
    # centred: rows 1..16, columns 2..17 of the scaled view; a crop keeps the values
    assert np.array_equal(d, np.tile(want[2:18], (16, 1)).astype(np.float32))


# ---------------------------------------------------------------------------------------------
# 2. eval writes nothing it was not asked to; 4. train --resume
# ---------------------------------------------------------------------------------------------


def test_eval_sgbm_without_json_writes_nothing(tiny_world, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["eval", str(tiny_world["ds"]), "--method", "sgbm", "--split", "train"]) == 0
    assert "not saved" in capsys.readouterr().out
    assert list(tmp_path.iterdir()) == []
    assert main(["eval", str(tiny_world["ds"]), "--method", "sgbm", "--split", "train", "--json", "r.json"]) == 0
    assert json.loads((tmp_path / "r.json").read_text())["num_samples"] == 1


def _lrs(run: Path) -> dict[int, float]:
    from synth.train.loop import read_log

    return {r["step"]: r["lr"] for r in read_log(run / "log.jsonl") if "lr" in r}


def test_train_resume_works_anywhere_takes_new_steps_and_validates_once(tiny_world, tmp_path, monkeypatch, capsys) -> None:
    from synth.train.loop import CHECKPOINT, read_log

    common = ["--crop", "32", "64", "--batch", "1", "--no-progress"]
    monkeypatch.chdir(tiny_world["ds"].parent)  # a relative dataset path, as typed
    run = tmp_path / "run"
    assert main(["train", "--dataset", "ds", "--out", str(run), "--steps", "1", *common]) == 0
    monkeypatch.chdir(tmp_path)  # elsewhere: the run stored its dataset path absolute
    assert main(["train", "--out", str(run), "--resume", "--steps", "3", "--no-progress"]) == 0
    assert "steps 1 -> 3" in capsys.readouterr().out
    import torch

    assert torch.load(run / CHECKPOINT, weights_only=True)["step"] == 3
    ref = tmp_path / "ref"
    assert main(["train", "--dataset", str(tiny_world["ds"]), "--out", str(ref), "--steps", "3", *common]) == 0
    got, want = _lrs(run), _lrs(ref)
    assert sorted(got) == [1, 2, 3]
    assert got[2] == pytest.approx(want[2]) and got[3] == pytest.approx(want[3]), (got, want)  # a 3-step schedule
    for _ in range(2):  # resuming a finished run again adds nothing
        assert main(["train", "--out", str(run), "--resume", "--no-progress"]) == 0
    vals = [r["step"] for r in read_log(run / "log.jsonl") if "val" in r]
    assert vals == sorted(set(vals)) and vals.count(3) == 1, vals
    assert main(["train", "--out", str(run), "--resume", "--steps", "2", "--no-progress"]) == 2
    assert "already at step 3" in one_error_line(capsys.readouterr().err)


def test_ctrl_c_in_training_keeps_the_steps_done(tiny_world, tmp_path, monkeypatch, capsys) -> None:
    import torch

    import synth.train.loop as loop

    real, calls = loop.disparity_loss, []

    def interrupted_at_step_3(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(loop, "disparity_loss", interrupted_at_step_3)
    run = tmp_path / "run"
    argv = ["train", "--dataset", str(tiny_world["ds"]), "--out", str(run), "--steps", "4", "--ckpt-every", "100",
            "--crop", "32", "64", "--batch", "1", "--no-progress"]
    assert main(argv) == 130
    assert "interrupted; a checkpoint at the step reached is kept" in one_error_line(capsys.readouterr().err)
    assert torch.load(run / loop.CHECKPOINT, weights_only=True)["step"] == 2
    monkeypatch.setattr(loop, "disparity_loss", real)
    assert main(["train", "--out", str(run), "--resume", "--no-progress"]) == 0
    assert [r["step"] for r in loop.read_log(run / loop.LOG) if "loss" in r] == [1, 2, 3, 4]


# ---------------------------------------------------------------------------------------------
# 7. Ctrl-C stops a pool run at once, leaving what --resume finishes
# ---------------------------------------------------------------------------------------------


def test_ctrl_c_stops_a_pool_run_within_seconds(tiny_world, tmp_path) -> None:
    """The workers hold their samples before the rename (the pause hook), as a long render
    would; SIGINT to the driver alone must end the run and its workers at once (a pool shutdown
    that waits for them never returns here)."""
    out = tmp_path / "ds"
    args = ["--config", str(tiny_world["cfg"]), "--num", "3", "--out", str(out), "--workers", "2", "--no-progress"]
    with paused_generate(args, tmp_path / "pause") as proc:
        wait_paused(proc, tmp_path / "pause", 2)
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        try:
            rc = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            kill_group(proc)
            pytest.fail(f"generate did not stop within 20 s of Ctrl-C; its stderr:\n{proc.stderr.read()}")
        elapsed = time.monotonic() - t0
        err = proc.stderr.read()
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:  # the workers go with the driver
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            pytest.fail("pool workers outlived the interrupted run")
    assert rc == 130, (rc, elapsed, err)  # no timing assertion: the 20 s above is only a hang guard
    assert one_error_line(err).startswith("synth generate: interrupted; complete samples are kept")
    assert all(p.name.startswith(".tmp-") for p in (out / "samples").iterdir())  # nothing half-done looks complete
    assert main(["generate", "--resume", "--out", str(out), "--num", "3", "--workers", "1", "--no-progress"]) == 0
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000", "000001", "000002"]


# ---------------------------------------------------------------------------------------------
# 6. make llvm: apt only when no libLLVM >= 16 is there, never failing on a glob
# ---------------------------------------------------------------------------------------------


def _make_llvm(tmp_path: Path, *extra: str, env: dict[str, str] | None = None) -> tuple[subprocess.CompletedProcess, Path]:
    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    fake = tmp_path / "bin"
    fake.mkdir(exist_ok=True)
    marker = tmp_path / "apt-called"
    for tool in ("apt-get", "sudo"):
        (fake / tool).write_text(f"#!/bin/sh\necho \"{tool} $*\" >> {marker}\nexit 1\n")
        (fake / tool).chmod(0o755)
    e = {**os.environ, "PATH": f"{fake}{os.pathsep}{os.environ['PATH']}", **(env or {})}
    r = subprocess.run(["make", "-s", "-C", str(REPO), "llvm", f"PYTHON={sys.executable}", *extra],
                       capture_output=True, text=True, env=e, timeout=120)
    return r, marker


def test_make_llvm_installs_nothing_when_a_libllvm_is_there(tmp_path) -> None:
    lib = tmp_path / "libLLVM-19.so"
    lib.write_bytes(b"")
    r, marker = _make_llvm(tmp_path, env={"DRJIT_LIBLLVM_PATH": str(lib)})
    assert r.returncode == 0, r.stdout + r.stderr
    assert not marker.exists(), marker.read_text()
    assert f"found: {lib}" in r.stdout


def test_make_llvm_without_one_tries_apt_or_says_what_to_do(tmp_path) -> None:
    r, marker = _make_llvm(tmp_path, "FIND_LLVM=false")
    assert r.returncode == 0, r.stdout + r.stderr  # never fatal: Mitsuba falls back to scalar_spectral
    if os.geteuid() == 0:
        assert "apt-get update" in marker.read_text() and "could not install libllvm19" in r.stdout
    else:  # the fake sudo refuses `sudo -n true`: no passwordless sudo
        assert "sudo -n true" in marker.read_text() and "apt-get install libllvm19" in r.stdout


# ---------------------------------------------------------------------------------------------
# synth preview
# ---------------------------------------------------------------------------------------------


def test_preview_gallery_holds_each_samples_figures_with_relative_links(tiny_world, tmp_path) -> None:
    from synth.dataset.preview import TILE_WIDTH_PX
    from synth.io import read_png

    ds, out = tiny_world["ds"], tmp_path / "pv"
    assert main(["preview", str(ds), "--out", str(out)]) == 0
    page = (out / "index.html").read_text()
    links = re.findall(r'(?:href|src)="([^"]+)"', page)
    assert links and all(not re.match(r"[a-z]+:|/", link) for link in links), links
    assert all((out / link).is_file() for link in links)
    for folder in sorted((ds / "samples").iterdir()):
        meta = json.loads((folder / "meta.json").read_text())
        lo, hi = meta["ground_truth"]["disparity_range_px"]
        err = meta["ground_truth"]["check"]["max_reprojection_error_px"]
        exp_ms = meta["cameras"][0]["sensor"]["exposure_s_used"] * 1000
        row = page[page.index(f"<b>{folder.name}</b>"):].split("</tr>")[0]
        assert f"disparity {lo:.0f}-{hi:.0f} px" in row and f"{err:.2e} px" in row and f"L {exp_ms:.3g} ms" in row, row
        sheet = read_png(out / f"{folder.name}.png")
        assert sheet.shape[1] == 3 * TILE_WIDTH_PX + 4 * 6 and sheet.dtype == np.uint8
    assert main(["preview", str(ds), "--out", str(out)]) == 0  # a preview folder is replaced, not refused


def test_preview_of_a_sweep_and_its_variant(tiny_world, tmp_path, capsys) -> None:
    import yaml

    sw = tmp_path / "sw"
    assert main(["sweep", str(tiny_world["ds"]), "--set", "sensor.ambient_level=0.5,2", "--out", str(sw), "--no-progress"]) == 0
    assert main(["preview", str(sw / "v001"), "--out", str(tmp_path / "pv1")]) == 0
    page = (tmp_path / "pv1" / "index.html").read_text()
    assert "sweep variant" in page and "ambient_level 2" in page
    scene = yaml.safe_load((tiny_world["ds"] / "samples" / "000000" / "scene.yaml").read_text())
    assert f"ambient/projector {scene['ambient']['ratio_to_projector'] * 2:.3g}" in page
    assert main(["preview", str(sw), "--out", str(tmp_path / "pvs")]) == 0
    top = (tmp_path / "pvs" / "index.html").read_text()
    assert 'href="v000/index.html"' in top and 'href="v001/index.html"' in top
    assert (tmp_path / "pvs" / "v001" / "000002.png").is_file()


def test_preview_colour_maps() -> None:
    import cv2

    from synth.dataset.preview import disparity_to_rgb, phase_to_rgb

    ph = phase_to_rgb(np.array([[-np.pi, np.pi, 0.0, np.nan]], np.float32))
    assert np.abs(ph[0, 0].astype(int) - ph[0, 1].astype(int)).max() <= 3, "the phase map is cyclic"
    assert np.abs(ph[0, 0].astype(int) - ph[0, 2].astype(int)).max() > 60 and list(ph[0, 3]) == [128, 128, 128]
    d = disparity_to_rgb(np.array([[10.0, 20.0, np.inf]], np.float32), 10.0, 20.0)
    turbo = cv2.applyColorMap(np.array([[0, 255]], np.uint8), cv2.COLORMAP_TURBO)[0, :, ::-1]
    assert np.array_equal(d[0, :2], turbo) and list(d[0, 2]) == [0, 0, 0]


# ---------------------------------------------------------------------------------------------
# synth stats: histograms and the network-range warning
# ---------------------------------------------------------------------------------------------


# the tiny world's 0.05-scale big pixels (a bin of 20 x 20 native pixels, 400x their light) saturate
# where the ambient light alone fills one colour cycle: the usability warnings have their own tests
# (tests/test_exposure.py -k usability); these check the GT statistics and the range warning
NO_USABILITY = ("--max-saturated", "1", "--dark-level", "0")


def test_stats_histograms_count_every_finite_gt_pixel(tiny_world, tmp_path, capsys) -> None:
    from synth.io import read_exr, read_pfm

    ds = tiny_world["ds"]
    assert main(["stats", str(ds), "--json", "--out", str(tmp_path / "st"), *NO_USABILITY]) == 0
    stats = json.loads(capsys.readouterr().out)
    d = np.concatenate([read_pfm(f / "disp0.pfm").ravel() for f in sorted((ds / "samples").iterdir())])
    z = np.concatenate([read_exr(f / "depth0.exr")["Z"].ravel() for f in sorted((ds / "samples").iterdir())])
    d, z = d[np.isfinite(d)], z[np.isfinite(z)]
    hd, hz = stats["ground_truth"]["disparity_px"], stats["ground_truth"]["depth_m"]
    assert sum(hd["counts"]) == d.size == hd["num_pixels"] and sum(hz["counts"]) == z.size
    assert hd["min"] == pytest.approx(float(d.min())) and hd["max"] == pytest.approx(float(d.max()))
    assert hz["min"] == pytest.approx(float(z.min())) and hz["max"] == pytest.approx(float(z.max()))
    assert abs(hd["median"] - float(np.median(d))) <= 1.0  # 1 px bins
    counts, _ = np.histogram(d, bins=np.asarray(hd["edges"]))
    assert counts.tolist() == hd["counts"]
    assert stats["warnings"] == []
    assert json.loads((tmp_path / "st" / "stats.json").read_text())["ground_truth"] == stats["ground_truth"]
    assert (tmp_path / "st" / "disparity_histogram.png").is_file() and (tmp_path / "st" / "depth_histogram.png").is_file()


def test_stats_warns_beyond_a_networks_range_and_names_the_remedy(tiny_world, capsys) -> None:
    assert main(["stats", str(tiny_world["ds"]), *NO_USABILITY]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "disparity (left GT" in captured.out
    assert main(["stats", str(tiny_world["ds"]), "--network-max-disp", "16", *NO_USABILITY]) == 0
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("synth stats: warning: disparity in the data reaches")
    scale = float(re.search(r"--scale ([0-9.]+)", line).group(1))
    top = float(re.search(r"reaches ([0-9.]+) px", line).group(1))
    assert "synth export" in line and "max-disparity" in line and scale * top <= 16.0 + 0.5


def test_the_warning_speaks_of_192_px_for_the_paper_preset() -> None:
    from synth.dataset.disparity_stats import disparity_warning

    hist = {"disparity_px": {"max": 676.0, "p99": 640.0, "num_pixels": 10, "counts": [10], "edges": [600, 700],
                             "network_max_disp_px": 192, "fraction_above_network_max": 1.0}}
    text = disparity_warning(hist)
    assert "676 px" in text and "192 px that IGEV-Stereo and RAFT-Stereo search" in text and "--scale 0.28" in text
