"""Never lose a user's data (issue 19): no command deletes or overwrites what it did not create,
resources stay bounded and failures say what they are, partial results are refused or named,
and every message and exit code is the right one.

The one-line-error cases (an output on its input, a folder of the user's, a deleted sample, a
value that is not finite, ...) are rows of ``tests/test_cli_hostile.py``'s table; this file
holds what needs more than one command or a look at the result. Renders are the session's tiny
dataset (``tiny_world``: 3 samples of 96x60) unless a test needs its own; storage faults come
from ``tests/faults.py`` (real where the machine allows it, injected at the write otherwise).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from faults import FullDisk
from synthtest import HANG_TIMEOUT_S, REPO, kill_group, paused_generate, wait_paused

from synth.cli import main

pytestmark = pytest.mark.render


def snapshot(root: Path) -> dict[str, str]:
    """Every entry under ``root``: a file's sha256, a link's target, a folder's mark."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def one_error_line(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("plan:", "config:"))]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.fixture
def ws(tiny_world, tmp_path) -> dict[str, Path]:
    """A copy of the tiny dataset and its config, a user's folder (with notes.txt) holding them."""
    root = tmp_path / "user"
    root.mkdir()
    (root / "notes.txt").write_text("my notes, not synth's\n")
    ds = root / "ds"
    shutil.copytree(tiny_world["ds"], ds, symlinks=True)
    cfg = root / "tiny.yaml"
    shutil.copy2(tiny_world["cfg"], cfg)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("\\documentclass{article}\n")
    return {"root": root, "ds": ds, "cfg": cfg, "sample": ds / "samples" / "000000", "mine": mine}


# ---------------------------------------------------------------------------------------------
# 1. An output on its own input, on the input's parent, on a user's folder: refused, untouched
# ---------------------------------------------------------------------------------------------

#: command -> (argv with OUT for the output, where OUT goes: on the input, on its parent, on a folder of the user's)
PLACEMENTS = {
    "generate": (lambda w, o: ["generate", "--config", str(w["cfg"]), "--num", "1", "--out", o, "--no-progress"],
                 lambda w: [w["cfg"], w["root"], w["mine"]]),
    "generate --resume": (lambda w, o: ["generate", "--num", "1", "--out", o, "--resume", "--no-progress"],
                          lambda w: [w["sample"], w["root"], w["mine"]]),
    "render": (lambda w, o: ["render", str(w["sample"] / "scene.yaml"), "--config", str(w["cfg"]), "--out", o],
               lambda w: [w["sample"] / "scene.yaml", w["sample"], w["mine"]]),
    "pattern": (lambda w, o: ["pattern", "--config", str(w["cfg"]), "--out", o],
                lambda w: [w["ds"], w["root"], w["mine"]]),
    "ppn": (lambda w, o: ["ppn", str(w["sample"] / "im0.png"), str(w["sample"] / "im1.png"), "--out", o],
            lambda w: [w["sample"] / "im0.png", w["sample"], w["mine"]]),
    "sweep": (lambda w, o: ["sweep", str(w["ds"]), "--set", "sensor.crosstalk=0.1", "--out", o, "--no-progress"],
              lambda w: [w["ds"], w["root"], w["mine"]]),
    "graycode": (lambda w, o: ["graycode", str(w["sample"] / "scene.yaml"), "--config", str(w["cfg"]), "--out", o],
                 lambda w: [w["sample"] / "scene.yaml", w["sample"], w["mine"]]),
    "preview": (lambda w, o: ["preview", str(w["ds"]), "--out", o], lambda w: [w["ds"], w["root"], w["mine"]]),
    "stats": (lambda w, o: ["stats", str(w["ds"]), "--out", o], lambda w: [w["ds"], w["root"], w["mine"]]),
    "export --force": (lambda w, o: ["export", str(w["ds"]), "--out", o, "--force"],
                       lambda w: [w["ds"], w["root"], w["mine"]]),
    "eval --save-pred": (lambda w, o: ["eval", str(w["ds"]), "--method", "sgbm", "--split", "train", "--save-pred", o],
                         lambda w: [w["ds"], w["root"], w["mine"]]),
    "eval --json": (lambda w, o: ["eval", str(w["ds"]), "--method", "sgbm", "--split", "train", "--json", o],
                    lambda w: [w["ds"] / "manifest.json", w["ds"] / "result.json", w["mine"] / "thesis.tex"]),
    "pointcloud": (lambda w, o: ["pointcloud", str(w["sample"]), "--out", o],
                   lambda w: [w["sample"] / "disp0.pfm", w["sample"] / "cloud.ply", w["mine"] / "thesis.tex"]),
    "train": (lambda w, o: ["train", "--dataset", str(w["ds"]), "--out", o, "--steps", "1", "--no-progress"],
              lambda w: [w["ds"], w["root"], w["mine"]]),
    "fit protocol": (lambda w, o: ["fit", "protocol", "--config", str(w["cfg"]), "--out", o, "--quiet"],
                     lambda w: [w["cfg"], w["root"], w["mine"]]),
}
WHERE = ("on its input", "on the input's parent", "on a user's folder")


@pytest.mark.parametrize("where", range(3), ids=WHERE)
@pytest.mark.parametrize("command", list(PLACEMENTS))
def test_an_output_never_lands_on_an_input_or_a_users_files(command, where, ws, capsys) -> None:
    """The guide's list for every command that writes: --out on its own input, on the input's
    parent (which holds the input and a user's file) and on a folder of the user's. Each is
    refused in one line, and not one byte of the user's tree changes."""
    make_argv, places = PLACEMENTS[command]
    out = places(ws)[where]
    argv = make_argv(ws, str(out))
    before = {k: snapshot(ws[k]) for k in ("root", "mine")}
    capsys.readouterr()
    rc = main(argv)
    line = one_error_line(capsys.readouterr().err)
    assert rc in (1, 2) and line.startswith(f"synth {argv[0]}: error: "), (rc, line)
    assert str(out) in line or str(out.resolve()) in line, line
    assert {k: snapshot(ws[k]) for k in ("root", "mine")} == before, f"{command} {WHERE[where]}: the user's tree changed"


# ---------------------------------------------------------------------------------------------
# 2. --force replaces only an earlier output of the same command (its marker)
# ---------------------------------------------------------------------------------------------


def test_force_replaces_only_an_earlier_export(ws, tmp_path, capsys) -> None:
    ds, out = ws["ds"], tmp_path / "sf"
    assert main(["export", str(ds), "--out", str(out)]) == 0
    assert json.loads((out / ".synth-output.json").read_text())["command"] == "export"
    assert main(["export", str(ds), "--out", str(out)]) == 0, "its own earlier export is replaced"
    pat = tmp_path / "pat"
    assert main(["pattern", "--config", str(ws["cfg"]), "--out", str(pat)]) == 0
    before = snapshot(pat)
    capsys.readouterr()
    assert main(["export", str(ds), "--out", str(pat), "--force"]) == 2, "another command's output is not an export"
    assert "holds no earlier export" in one_error_line(capsys.readouterr().err)
    assert snapshot(pat) == before
    assert main(["pattern", "--config", str(ws["cfg"]), "--out", str(pat)]) == 0, "pattern replaces its own output"


def test_pattern_written_over_a_datasets_is_found_by_check(ws, capsys) -> None:
    """`synth pattern --out DATASET` is refused now; a pattern that got there anyway (written by
    hand, an older synth) is found by `synth check`, which compares every pattern file with the
    pattern of the dataset's own config."""
    from synth.rig.pattern import PatternConfig, make_pattern, save_pattern

    ds = ws["ds"]
    assert main(["check", str(ds)]) == 0
    save_pattern(make_pattern(PatternConfig(seed=99)), ds)
    capsys.readouterr()
    assert main(["check", str(ds)]) == 1
    out = capsys.readouterr().out
    for name in ("pattern.png", "pattern_phase.exr", "pattern_phase.npy", "pattern.yaml"):
        assert f"dataset: {name} does not match the pattern of the dataset's config" in out, out


# ---------------------------------------------------------------------------------------------
# 3. Bounded resources
# ---------------------------------------------------------------------------------------------


def _peak_bytes(num: int, tmp_path: Path) -> int:
    """Peak traced Python memory of generate_dataset(num) with an executor that renders nothing
    (every unit reported done at once): the bookkeeping of a run of ``num`` samples alone."""
    import tracemalloc

    from synth.config import load_config
    from synth.dataset.executors import EXECUTORS, SampleOutcome
    from synth.dataset.generate import generate_dataset
    from synth.pipeline import GenerationContext

    def instant(sample_fn, ctx, samples_dir, units, opts):
        for u in units:
            yield SampleOutcome(u.index, ok=True, attempts=1, record={})

    EXECUTORS._items["instant-test"] = instant
    try:
        ctx = GenerationContext.build(load_config(None, ["rig.resolution_scale=0.05"]))
        tracemalloc.start()
        summary = generate_dataset(ctx, tmp_path / f"ds{num}", num, progress=False, executor="instant-test")
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    finally:
        EXECUTORS._items.pop("instant-test", None)
    assert summary.rendered_now == num
    return peak


def test_generation_memory_does_not_grow_with_the_number_of_samples(tmp_path) -> None:
    """generate --num 1000000000 grew to 22.7 GB: the work-unit lists, the report's lists. The
    bookkeeping is now lazy and counted: 50,000 samples peak where 500 do. Measured here (peak
    traced Python memory, the dataset root's pattern files dominate it): 2,000 -> 44.9 MiB,
    200,000 -> 44.8 MiB; a list of 50,000 work units alone takes 7.8 MiB."""
    small, large = _peak_bytes(500, tmp_path), _peak_bytes(50_000, tmp_path)
    assert large < small + 2 * 2**20, (small, large)


def test_a_run_the_disk_cannot_hold_is_refused_up_front(tmp_path, capsys) -> None:
    """--dry-run says what the real run would do: the same refusal, before anything is made."""
    out = tmp_path / "ds"
    argv = ["generate", "--num", "1000000000", "--set", "rig.resolution_scale=0.2", "--out", str(out)]
    lines = []
    for extra in (["--dry-run"], []):
        capsys.readouterr()
        assert main([*argv, *extra]) == 2
        lines.append(one_error_line(capsys.readouterr().err))
    assert lines[0] == lines[1] and "the disk has" in lines[0] and "per sample" in lines[0], lines
    assert not out.exists()


def _items_that_must_not_be_read_ahead(limit: int):
    for i in range(10**9):
        if i >= limit:
            raise AssertionError(f"the pool read item {i}: it must not read more than a window ahead")
        yield -i


def test_the_pool_reads_its_items_lazily_and_stops_when_closed() -> None:
    from synth.dataset.executors import pool_imap

    stream = pool_imap(abs, _items_that_must_not_be_read_ahead(3 + 4), 2, window=4)
    got = [next(stream) for _ in range(3)]
    stream.close()  # stops the workers at once (the rest of a billion items is never read)
    assert all(r == abs(x) for x, r in got) and {x for x, _ in got} <= {-i for i in range(7)}


def test_pool_map_keeps_the_order_raises_the_error_and_names_a_dead_worker() -> None:
    from synth.dataset.executors import WorkerDied, pool_map

    assert pool_map(abs, [-3, -1, -2, -7], 2, limits=()) == [3, 1, 2, 7]
    with pytest.raises(ValueError, match="invalid literal"):
        pool_map(int, ["1", "x", "3"], 2, limits=())
    from faults import exit_after

    with pytest.raises(WorkerDied, match="item 1 of 2"):  # item 0 returns at once, item 1 kills its worker
        pool_map(exit_after, [0.0, 2.0], 2, limits=())


def test_a_grid_above_the_limit_is_refused_before_any_variant_is_built() -> None:
    from synth.dataset.sweep import SweepAxis, SweepPlan, check_grid_size
    from synth.errors import ConfigError

    plan = SweepPlan((SweepAxis("sensor.crosstalk", tuple(range(100))), SweepAxis("ambient.level", tuple(range(100)))))
    with pytest.raises(ConfigError, match=r"10000 variants .* more than --max-variants 1000.*--max-variants 10000"):
        check_grid_size(plan)
    assert check_grid_size(plan, 10_000) == 10_000
    assert check_grid_size(SweepPlan(plan.axes, "random", 8), 1000) == 8


def test_a_stopped_sweep_leaves_no_empty_variant_folder(ws, tmp_path, monkeypatch, capsys) -> None:
    """Ctrl-C after the first variant sample: v000 keeps its sample for --resume, v001 (made for
    the sample that was interrupted) is gone, no .tmp-* remains; --resume finishes it."""
    import synth.dataset.sweep as sweep

    real, calls = sweep.develop_variant_sample, []

    def interrupted_second(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(sweep, "develop_variant_sample", interrupted_second)
    out = tmp_path / "sw"
    argv = ["sweep", str(ws["ds"]), "--set", "sensor.crosstalk=0,0.1", "--out", str(out), "--no-progress"]
    assert main(argv) == 130
    names = sorted(p.name for p in out.iterdir())
    assert names == [".synth-lock", "sweep.json", "v000"], names
    assert sorted(p.name for p in (out / "v000" / "samples").iterdir()) == ["000000"]
    monkeypatch.setattr(sweep, "develop_variant_sample", real)
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    assert not _says_nan(capsys.readouterr().out)
    for v in ("v000", "v001"):
        assert sorted(p.name for p in (out / v / "samples").iterdir()) == ["000000", "000001", "000002"]
    capsys.readouterr()
    assert main([*argv, "--resume"]) == 0
    summary = capsys.readouterr().out
    assert "nothing left to develop" in summary and not _says_nan(summary), summary


# ---------------------------------------------------------------------------------------------
# 4. A full disk: the file is named, the disk is called full, nothing partial is left
# ---------------------------------------------------------------------------------------------


def test_generate_on_a_full_disk(tiny_world, tmp_path, capsys) -> None:
    with FullDisk(tmp_path / "disk") as disk:
        print(f"full disk by {disk.technique}")
        ds = disk.folder / "ds"
        argv = ["generate", "--config", str(tiny_world["cfg"]), "--out", str(ds), "--workers", "1", "--no-progress"]
        assert main([*argv, "--num", "1"]) == 0
        before = snapshot(ds / "samples")
        # room for the up-front estimate of a sample (228 kB, estimated low on purpose: it is made
        # of full-resolution file sizes) but not for the sample itself (350 kB measured)
        disk.fill(300_000)
        capsys.readouterr()
        assert main([*argv, "--num", "2", "--resume"]) == 1
        line = one_error_line(capsys.readouterr().err)
        assert "sample 000001: cannot write" in line and "/samples/.tmp-000001-" in line, line
        assert "No space left on device (ENOSPC)" in line and "the disk is full" in line, line
        assert "1 complete samples kept" in line, line
        assert snapshot(ds / "samples") == before, "a complete sample was touched, or a partial one left"
        disk.free()
        assert main([*argv, "--num", "2", "--resume"]) == 0
        assert main(["check", str(ds)]) == 0


def test_sweep_on_a_full_disk_leaves_no_partial_folder(tiny_world, tmp_path, capsys) -> None:
    with FullDisk(tmp_path / "disk") as disk:
        print(f"full disk by {disk.technique}")
        out = disk.folder / "sw"
        disk.fill(80_000)  # the sweep folder and a variant root fit, not one variant sample (~150 kB)
        capsys.readouterr()
        rc = main(["sweep", str(tiny_world["ds"]), "--set", "sensor.crosstalk=0,0.1", "--out", str(out),
                   "--no-progress"])
        line = one_error_line(capsys.readouterr().err)
        assert rc == 1 and "No space left on device (ENOSPC)" in line and "the disk is full" in line, line
        assert f"cannot write {out}/v000/" in line, f"the file is named: {line}"
        assert "left nothing" in line, line
        assert not out.exists(), sorted(str(p) for p in out.rglob("*"))


def test_a_command_output_on_a_full_disk_leaves_nothing(ws, tmp_path, capsys) -> None:
    with FullDisk(tmp_path / "disk") as disk:
        print(f"full disk by {disk.technique}")
        disk.fill(100_000)  # a pattern output holds ~4.7 MB
        out = disk.folder / "pat"
        capsys.readouterr()
        assert main(["pattern", "--config", str(ws["cfg"]), "--out", str(out)]) == 1
        line = one_error_line(capsys.readouterr().err)
        assert "No space left on device (ENOSPC)" in line and "the disk is full" in line and "pattern" in line, line
        assert [p.name for p in disk.folder.iterdir() if p.name != ".filler"] == []


# ---------------------------------------------------------------------------------------------
# 5. One writer per dataset: the second run is told which process holds it
# ---------------------------------------------------------------------------------------------


def test_a_second_run_into_the_same_out_names_the_first(tiny_world, tmp_path) -> None:
    out = tmp_path / "ds"
    args = ["--config", str(tiny_world["cfg"]), "--out", str(out), "--num", "3", "--workers", "1", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
    with paused_generate(args, tmp_path / "pause") as proc:
        wait_paused(proc, tmp_path / "pause", 1)
        for extra in ([], ["--resume"]):  # a fresh run and a concurrent --resume
            r = subprocess.run([sys.executable, "-m", "synth.cli", "generate", *args, *extra], capture_output=True,
                               text=True, env=env, timeout=HANG_TIMEOUT_S)
            line = one_error_line(r.stderr)
            assert r.returncode == 1, line
            assert f"another synth run is writing it (pid {proc.pid} on" in line and "synth generate" in line, line
        kill_group(proc)
    r = subprocess.run([sys.executable, "-m", "synth.cli", "generate", *args, "--resume"], capture_output=True,
                       text=True, env=env, timeout=HANG_TIMEOUT_S)
    assert r.returncode == 0, r.stderr  # kill -9 released the lock


# ---------------------------------------------------------------------------------------------
# 6. Partial or meaningless results are refused or named
# ---------------------------------------------------------------------------------------------


def _strict_json(path: Path):
    def refuse(name):
        raise AssertionError(f"{path}: bare {name} is not JSON")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_eval_of_missing_predictions_writes_valid_json(ws, tmp_path, capsys) -> None:
    from synth.io import read_pfm, write_pfm

    pred = tmp_path / "pred"
    pred.mkdir()
    for s in ("000000", "000001", "000002"):
        d = read_pfm(ws["ds"] / "samples" / s / "disp0.pfm")
        write_pfm(pred / f"{s}.pfm", np.full_like(d, np.inf))  # no prediction anywhere
    capsys.readouterr()
    assert main(["eval", str(ws["ds"]), "--pred", str(pred), "--split", "val"]) == 0
    table = capsys.readouterr().out
    assert "inf" in table and not _says_nan(table), table
    result = _strict_json(pred / "eval_val.json")
    assert result["metrics"]["all"]["epe"] is None and result["metrics"]["all"]["n_valid"] > 0
    assert main(["eval", str(ws["ds"]), "--pred", str(pred), "--split", "val"]) == 0, "replaces its own result"


def test_no_module_writes_json_without_the_strict_writer() -> None:
    """json.dump(s) would write bare NaN/Infinity: every JSON file synth writes goes through
    synth.io.text.json_text / write_json (allow_nan=False, non-finite -> null), the study's
    included."""
    exempt = {"synth/io/text.py"}
    offenders = []
    for p in sorted((REPO / "synth").rglob("*.py")):
        rel = str(p.relative_to(REPO))
        if rel in exempt:
            continue
        for n, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1):
            if ("json.dump(" in line or "json.dumps(" in line) and "allow_nan=False" not in line \
                    and "not written anywhere" not in line:
                offenders.append(f"{rel}:{n}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_preview_of_an_interrupted_sweep_says_so(ws, tmp_path, capsys) -> None:
    out = tmp_path / "sw"
    assert main(["sweep", str(ws["ds"]), "--set", "sensor.crosstalk=0,0.1", "--out", str(out), "--no-progress"]) == 0
    shutil.rmtree(out / "v001")  # as a stopped run leaves it: v001 never started
    capsys.readouterr()
    assert main(["preview", str(out), "--out", str(tmp_path / "pv")]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "incomplete sweep: 1 of 2 variants, 3 of 6 variant samples" in err, err
    assert "incomplete sweep" in (tmp_path / "pv" / "index.html").read_text()


# ---------------------------------------------------------------------------------------------
# 7. Exit codes and messages
# ---------------------------------------------------------------------------------------------


def test_output_folders_follow_the_umask(ws, tmp_path) -> None:
    old = os.umask(0o027)
    try:
        outs = {
            "pattern": (["pattern", "--config", str(ws["cfg"])], tmp_path / "pattern"),
            "ppn": (["ppn", str(ws["sample"] / "im0.png"), str(ws["sample"] / "im1.png")], tmp_path / "ppn"),
            "export": (["export", str(ws["ds"])], tmp_path / "export"),
            "preview": (["preview", str(ws["ds"])], tmp_path / "preview"),
            "stats": (["stats", str(ws["ds"])], tmp_path / "stats"),
            "sweep": (["sweep", str(ws["ds"]), "--set", "sensor.crosstalk=0.1", "--no-progress"], tmp_path / "sweep"),
        }
        for name, (argv, out) in outs.items():
            assert main([*argv, "--out", str(out)]) == 0, name
            assert (out.stat().st_mode & 0o777) == 0o750, f"{name}: {oct(out.stat().st_mode & 0o777)}"
        assert (tmp_path / "sweep" / "v000" / "samples" / "000000").stat().st_mode & 0o777 == 0o750
    finally:
        os.umask(old)


def test_ppn_of_a_samples_own_images_reproduces_its_ppn(ws, tmp_path, capsys) -> None:
    """The defaults come from the sample (its ISP's linear tone, its PPN config): wherever
    im0.png holds the signal (no channel clipped at 0 or 255; the sample's own PPN decodes the
    ISP's linear output before the 8-bit clip), the phase matches the sample's within the 8-bit
    rounding. Measured on the tiny sample: masks agree on 99.98 % of the pixels, phase error
    median 0.008 rad and modulation ratio 1.0004 on the unclipped pixels; with the former
    default (--inverse-tone srgb) the masks agree on 84-89 % and the phase error is 0.20 rad."""
    from synth.io import read_exr, read_png

    s = ws["sample"]
    assert main(["ppn", str(s / "im0.png"), str(s / "im1.png"), "--out", str(tmp_path / "p")]) == 0
    assert "settings from" in capsys.readouterr().out
    for v in (0, 1):
        mine, theirs = read_exr(tmp_path / "p" / f"ppn{v}.exr"), read_exr(s / f"ppn{v}.exr")
        m_ok, t_ok = mine["modulation"] >= 0.01, theirs["modulation"] >= 0.01
        assert np.mean(m_ok == t_ok) > 0.995  # measured 0.9998 and 1.0
        im = read_png(s / f"im{v}.png")
        signal = m_ok & t_ok & ~((im >= 255) | (im <= 0)).any(axis=2)
        assert signal.sum() > 100
        err = np.abs(np.angle(np.exp(1j * (mine["phase"][signal] - theirs["phase"][signal]))))
        assert np.median(err) < 0.02  # rad; measured 0.008 and 0.009 (8-bit rounding)
        ratio = np.median(mine["modulation"][signal] / theirs["modulation"][signal])
        assert abs(ratio - 1.0) < 0.01  # measured 1.0004 and 1.0001
    text = subprocess.run([sys.executable, "-m", "synth.cli", "ppn", "--help"], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)}).stdout
    assert "decoder 'standard' by default" in " ".join(text.split()) and "(paper eq. 4)" not in text


def _says_nan(text: str) -> bool:
    import re

    return re.search(r"\bnan\b", text, re.IGNORECASE) is not None


def test_summaries_never_say_nan(ws, tmp_path, capsys) -> None:
    ds = ws["ds"]
    capsys.readouterr()
    assert main(["generate", "--num", "3", "--out", str(ds), "--resume", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "nothing left to render" in out and not _says_nan(out), out
    run = tmp_path / "run"
    common = ["--crop", "32", "64", "--batch", "1", "--no-progress"]
    assert main(["train", "--dataset", str(ds), "--out", str(run), "--steps", "1", *common]) == 0
    first = capsys.readouterr().out
    assert "validation (val split): EPE" in first and "val val" not in first, first
    assert main(["train", "--out", str(run), "--resume", "--no-progress"]) == 0  # a finished run
    again = capsys.readouterr().out
    loss = first.split("last loss ")[1].split(";")[0]
    assert not _says_nan(again) and f"last loss {loss}" in again, (first, again)


def test_train_takes_a_sweep_folder_as_its_help_says(ws, tmp_path, capsys) -> None:
    sw = tmp_path / "sw"
    assert main(["sweep", str(ws["ds"]), "--set", "sensor.crosstalk=0,0.1", "--out", str(sw), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["train", "--dataset", str(sw), "--out", str(tmp_path / "run"), "--steps", "1", "--crop", "32", "64",
                 "--batch", "1", "--no-progress"]) == 0
    assert "validation (val split): EPE" in capsys.readouterr().out


def test_graycode_shows_its_progress(ws, tmp_path, capfd) -> None:
    rc = main(["graycode", str(ws["sample"] / "scene.yaml"), "--config", str(ws["cfg"]), "--out", str(tmp_path / "gc"),
               "--gc", "spp=4"])
    err = capfd.readouterr().err
    assert rc == 0 and "Gray-code renders" in err, err
    total = int(err.split("Gray-code renders")[-1].split("/")[1].split()[0].rstrip("["))
    assert total > 20, err  # every basis image, both cameras, three renders each


def test_pattern_flatness_is_measured_over_its_phase_levels() -> None:
    from synth.commands.pattern import format_report
    from synth.rig.pattern import PatternConfig, make_pattern, pattern_quality

    cfg = PatternConfig()
    q = pattern_quality(make_pattern(cfg), max_disp_px=64)
    # the default fringe: 16 cells per period -> 16 levels, each 1/16 of the pixels (a count
    # made here from the phase map itself, not by the function under test)
    levels, counts = np.unique(make_pattern(cfg).phase_rad, return_counts=True)
    assert q.n_phase_levels == levels.size == 16
    assert q.level_max_min_ratio == pytest.approx(counts.max() / counts.min())
    assert q.level_max_min_ratio < 1.01 and math.isinf(q.hist_max_min_ratio)  # 20 of the 36 bins are empty
    text = format_report(q, cfg)
    assert "flatness over the 16 phase levels" in text and "inf" not in text, text


def test_pointcloud_error_image_is_scaled_robustly_with_its_legend_inside(ws, tmp_path, capsys) -> None:
    from synth.io import read_pfm, read_png, write_pfm
    from synth.train.pointcloud import LEGEND_WIDTH_PX, robust_upper

    s = ws["sample"]
    gt = read_pfm(s / "disp0.pfm")
    rng = np.random.default_rng(0)
    pred = gt + rng.normal(0.0, 0.05, gt.shape).astype(np.float32)
    wild = rng.random(gt.shape) < 0.05
    pred[wild] = gt[wild] * 0.2  # 5 % gross mismatches: depth errors of metres
    write_pfm(tmp_path / "pred.pfm", pred)
    assert main(["pointcloud", str(s), "--pred", str(tmp_path / "pred.pfm"), "--out", str(tmp_path / "c.ply")]) == 0
    side = json.loads((tmp_path / "c_depth_error.png.json").read_text())
    # an independent robust scale: median + 4 * 1.4826 * MAD of the errors the image shows
    from synth.io import read_calib

    calib = read_calib(s / "calib.txt")
    fxb = float(calib["K0"][0, 0]) * calib["baseline"] / 1000.0
    ok = np.isfinite(gt) & np.isfinite(pred) & (pred + calib["doffs"] > 0)
    e = np.abs(fxb / (pred[ok] + calib["doffs"]) - fxb / (gt[ok] + calib["doffs"])) * 1000.0
    med = np.median(e)
    assert side["vmax"] == pytest.approx(min(med + 4 * 1.4826 * np.median(np.abs(e - med)), np.percentile(e, 99)),
                                         rel=1e-3)
    assert side["vmax"] < 0.05 * e.max(), "outliers must not set the scale"
    assert robust_upper(np.array([1.0, 1.0, 1.0])) == 1.0
    img = read_png(tmp_path / "c_depth_error.png")
    h, w = gt.shape
    assert img.shape[0] > h + 30 and img.shape[1] == max(w, LEGEND_WIDTH_PX), img.shape
    legend = img[h:]
    assert (legend < 250).any(axis=2).mean() > 0.05, "the colour bar and its ticks are drawn under the data"


# ---------------------------------------------------------------------------------------------
# 8. The one atomic-folder mechanism and the placement rules, as units
# ---------------------------------------------------------------------------------------------


def test_atomic_folder_keeps_an_identical_complete_folder_and_refuses_an_incomplete_one(tmp_path) -> None:
    from synth.io.atomic import FolderExistsError, atomic_folder

    complete = lambda p: (p / "meta.json").is_file()  # noqa: E731
    final = tmp_path / "000001"
    stale = tmp_path / ".tmp-000001-77"
    stale.mkdir()
    (stale / "junk").write_text("from a killed process with the same pid")
    with atomic_folder(final, tmp_name=stale.name, policy="keep_complete", complete=complete) as f:
        assert sorted(p.name for p in f.tmp.iterdir()) == [], "a leftover of the same name is cleared first"
        (f.tmp / "meta.json").write_text("mine")
    assert not f.kept_existing and (final / "meta.json").read_text() == "mine" and not stale.exists()
    with atomic_folder(final, tmp_name=stale.name, policy="keep_complete", complete=complete) as f:
        (f.tmp / "meta.json").write_text("the loser's")
    assert f.kept_existing and (final / "meta.json").read_text() == "mine", "the first complete folder won"
    assert not stale.exists()
    half = tmp_path / "000002"
    half.mkdir()
    (half / "im0.png").write_text("half a sample")
    with pytest.raises(FolderExistsError):
        with atomic_folder(half, tmp_name=".tmp-000002-77", policy="keep_complete", complete=complete) as f:
            (f.tmp / "meta.json").write_text("x")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000001", "000002"], "nothing left behind"
    with pytest.raises(RuntimeError):
        with atomic_folder(tmp_path / "x", policy="refuse") as f:
            raise RuntimeError("a failure half-way")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000001", "000002"]


def test_atomic_output_dir_replaces_only_its_own_commands_output(tmp_path) -> None:
    from synth.errors import ConfigError
    from synth.io.atomic import atomic_output_dir

    out = tmp_path / "a" / "b" / "out"
    with atomic_output_dir(out, command="stats") as tmp:
        (tmp / "x.txt").write_text("1")
    assert json.loads((out / ".synth-output.json").read_text())["command"] == "stats"
    with atomic_output_dir(out, command="stats") as tmp:  # its own: replaced whole
        (tmp / "y.txt").write_text("2")
    assert sorted(p.name for p in out.iterdir()) == [".synth-output.json", "y.txt"]
    with pytest.raises(ConfigError, match="not an earlier output of synth pattern"):
        with atomic_output_dir(out, command="pattern"):
            pass
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("x")
    with pytest.raises(ConfigError, match="not empty"):
        with atomic_output_dir(mine, command="stats"):
            pass
    deep = tmp_path / "new" / "deeper" / "out"
    with pytest.raises(RuntimeError):
        with atomic_output_dir(deep, command="stats") as tmp:
            (tmp / "x").write_text("half")
            raise RuntimeError("failed half-way")
    assert not (tmp_path / "new").exists(), "the parents it made are removed with the temporary folder"


def test_the_placement_rules(tmp_path) -> None:
    from synth.errors import ConfigError
    from synth.io.outputs import check_output_place

    ds = tmp_path / "ds"
    (ds / "samples" / "000000").mkdir(parents=True)
    (ds / "dataset.json").write_text("{}")
    (tmp_path / "c.yaml").write_text("seed: 1\n")
    for out, inputs, needle in (
        (ds, [("DATASET", ds)], "is the input DATASET"),
        (tmp_path, [("DATASET", ds)], "contains the input DATASET"),
        (ds / "x", [("DATASET", ds)], "lies inside the input DATASET"),
        (tmp_path / "c.yaml", [("--config", tmp_path / "c.yaml")], "is the input --config"),
        (ds / "samples" / "000000" / "x.ply", [], "lies inside the dataset"),
        (ds, [], "is the dataset"),
    ):
        with pytest.raises(ConfigError, match=needle):
            check_output_place(out, inputs)
    check_output_place(ds / "preview", [("DATASET", ds)], allowed_in_dataset=("preview",))
    check_output_place(ds, [], own_dataset=lambda root: True)  # generate --resume into its dataset
    check_output_place(tmp_path / "elsewhere", [("DATASET", ds), ("--config", tmp_path / "c.yaml")])
    link = tmp_path / "link"
    link.symlink_to(ds)
    with pytest.raises(ConfigError, match="is the input DATASET"):  # a link to the input is the input
        check_output_place(link, [("DATASET", ds)])
