"""Executors: the same dataset, byte for byte, from 1 worker, 2 local workers and Ray with 2 CPUs;
the registry, argument errors and Ray as an optional extra."""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

import pytest
from synthtest import run_synth as synth
from synthtest import tiny_config as write_tiny_config

from synth.cli import main

REPO = Path(__file__).resolve().parent.parent




def tree_digest(out: Path) -> dict[str, str]:
    """Every image/array file of every sample (PNG, PFM, EXR), and the splits."""
    files = [p for p in sorted((out / "samples").rglob("*")) if p.suffix in (".png", ".pfm", ".exr", ".txt", ".yaml")]
    files += sorted((out / "splits").glob("*.txt"))
    return {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory) -> Path:
    return write_tiny_config(tmp_path_factory.mktemp("cfg") / "tiny.yaml", seed=9)


@pytest.mark.render
def test_same_dataset_from_every_executor(tiny_config, tmp_path):
    import ray  # noqa: F401  (the test extra installs it: this test must run, not skip)
    digests = {}
    for name, extra in (("1 worker", ["--workers", "1"]), ("2 local workers", ["--workers", "2"]),
                        ("ray, 2 CPUs", ["--executor", "ray", "--workers", "2"])):
        out = tmp_path / name.replace(" ", "_").replace(",", "")
        r = synth("generate", "--config", str(tiny_config), "--num", "3", "--out", str(out), "--no-progress", *extra)
        assert "done: 3 samples" in r.stdout, r.stdout
        digests[name] = tree_digest(out)
        assert len(digests[name]) >= 3 * 20
    ref = digests["1 worker"]
    for name, d in digests.items():
        assert d == ref, f"{name} differs from 1 worker in {sorted(k for k in ref if d.get(k) != ref[k])[:5]}"


def test_unknown_executor_and_bad_numbers(tmp_path, capsys):
    base = ["generate", "--num", "1", "--out", str(tmp_path / "o"), "--dry-run"]
    assert main([*base, "--executor", "lokal"]) == 2
    assert "--executor: unknown executor 'lokal'" in capsys.readouterr().err
    assert main([*base, "--workers", "0"]) == 2
    assert "--workers must be >= 1" in capsys.readouterr().err
    assert main([*base, "--retries", "-1"]) == 2
    assert "--retries must be >= 0" in capsys.readouterr().err
    assert main([*base, "--workers", "3", "--executor", "ray"]) == 0
    assert "executor ray, 3 worker(s)" in capsys.readouterr().out


def test_ray_missing_is_a_clear_error(monkeypatch):
    from synth.errors import ConfigError
    from synth.dataset.executors import import_ray

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ConfigError, match=r"Ray is not installed.*pip install 'ray\[default\]'"):
        import_ray()


def test_registry_and_threads():
    from synth.dataset.executors import EXECUTORS, ExecutorOptions, available_cores

    assert {"local", "ray"} <= set(EXECUTORS)
    assert ExecutorOptions(workers=1).threads_per_worker == available_cores()
    assert ExecutorOptions(workers=10**6).threads_per_worker == 1


def test_work_units_do_not_depend_on_order_or_workers(monkeypatch, tmp_path):
    """The units run_generation hands to an executor carry seed = sample_seed(dataset seed,
    index), whatever the order, the subset (a resume renders only the missing indices) or the
    worker count: observed through an executor registered for the test that records its units
    (and renders nothing; the rendering path is tests/test_reliability.py's kill/resume test)."""
    from synth.config import load_config
    from synth.dataset.executors import EXECUTORS, ExecutorOptions, SampleOutcome, run_generation
    from synth.dataset.generate import generate_sample
    from synth.dataset.writer import sample_seed

    seen: list[list[tuple[int, int]]] = []

    def recording(sample_fn, ctx, samples_dir, units, opts):
        got: list[tuple[int, int]] = []
        seen.append(got)
        for u in units:  # units is a lazy iterable: read once
            got.append((u.index, u.seed))
            yield SampleOutcome(u.index, ok=True, attempts=1, record={})

    monkeypatch.setitem(EXECUTORS._items, "recording", recording)

    class Ctx:
        cfg = load_config(None, ["seed=9"])

    for indices, workers in ((range(50), 1), (reversed(range(50)), 4), ([31, 7, 3], 2)):
        report = run_generation(Ctx(), tmp_path, indices, sample_fn=generate_sample, executor="recording", options=ExecutorOptions(workers=workers),
                                progress=False)
        # the report counts (its size must not grow with N); every unit handed over was rendered
        assert report.rendered == len(seen[-1]) and report.ok
    full = dict(seen[0])
    assert dict(seen[1]) == full and all(full[i] == s for i, s in seen[2])
    assert [i for i, _ in seen[1]] == list(reversed(range(50)))  # handed over in the caller's order
    assert len(set(full.values())) == 50
    # a function of (dataset seed, index) only: another dataset seed gives other seeds
    assert all(s == sample_seed(9, i) for i, s in full.items())
    assert not {sample_seed(10, i) for i in range(50)} & set(full.values())


def _fails_its_gt_check(ctx, index, samples_dir):
    from synth.errors import GroundTruthError

    raise GroundTruthError(f"sample {index:06d}: ground-truth check failed")


def _fails_otherwise(ctx, index, samples_dir):
    raise OSError("a flaky network mount")


def test_a_ground_truth_error_is_attempted_once(tmp_path):
    """A failed GT check is deterministic (same config and seed, same sample, same failure): one
    attempt, and the error line says so; any other failure keeps its retries."""
    from synth.config import load_config
    from synth.dataset.executors import WorkUnit, run_unit
    from synth.dataset.writer import sample_seed

    cfg = load_config(None, ["rig.resolution_scale=0.05"])
    unit = WorkUnit(0, sample_seed(cfg.seed, 0))
    gt = run_unit(_fails_its_gt_check, cfg, tmp_path, unit, retries=2)
    assert not gt.ok and gt.attempts == 1
    assert gt.error == "GroundTruthError: sample 000000: ground-truth check failed (deterministic: not retried)"
    other = run_unit(_fails_otherwise, cfg, tmp_path, unit, retries=2)
    assert not other.ok and other.attempts == 3 and other.error == "OSError: a flaky network mount"


@pytest.mark.render
def test_a_failed_gt_check_is_rendered_once(tiny_config, tmp_path):
    """A real sample whose GT check cannot pass (a tolerance of 1e-9 px, below the float32
    rounding of the disparity): the run records it after one render."""
    out = tmp_path / "ds"
    r = synth("generate", "--config", str(tiny_config), "--num", "1", "--out", str(out), "--no-progress",
              "--set", "render.gt_tolerance_px=1e-9", check=False)
    assert r.returncode == 1, r.stderr
    assert "000000 after 1 attempt(s): GroundTruthError: sample 000000: ground-truth check failed" in r.stderr
    assert "(deterministic: not retried)" in r.stderr
    assert "failed after 1 attempt(s)" in (out / "errors" / "000000.txt").read_text(encoding="utf-8")


def test_mismatched_unit_is_a_failed_outcome_not_a_crash(tmp_path):
    from synth.config import load_config
    from synth.dataset.executors import WorkUnit, run_unit
    from synth.dataset.generate import generate_sample

    cfg = load_config(None, ["rig.resolution_scale=0.05"])
    o = run_unit(generate_sample, cfg, tmp_path, WorkUnit(0, 12345), retries=1)
    assert not o.ok and o.attempts == 2 and "does not match" in o.error and "Traceback" in o.traceback


def test_every_process_renders_with_a_kernel_cache_of_its_own(tmp_path):
    """Dr.Jit/OptiX processes sharing one kernel-cache directory can fail (drjit #115/#130): each
    process claims a directory no live process holds, before Dr.Jit starts, and Mitsuba's
    kernels land there. Three processes at once get three directories; a later one reuses a
    released slot (a warm cache)."""
    import subprocess
    import sys
    import time

    from synthtest import REPO

    env = {**os.environ, "SYNTH_KERNEL_CACHE": str(tmp_path / "cache"), "PYTHONPATH": str(REPO)}
    env.pop("DRJIT_CACHE_DIR", None)
    hold = ("import sys, time; from synth.render.backend import claim_kernel_cache_dir; "
            "print(claim_kernel_cache_dir(), flush=True); time.sleep(float(sys.argv[1]))")
    procs = [subprocess.Popen([sys.executable, "-c", hold, "4"], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(3)]
    dirs = [p.stdout.readline().strip() for p in procs]
    for p in procs:
        p.wait(timeout=60)
    assert len(set(dirs)) == 3 and all(d.startswith(str(tmp_path / "cache")) for d in dirs), dirs
    render = ("import os, numpy as np; from synth.render.backend import mitsuba; mi = mitsuba(); "
              "img = mi.render(mi.load_dict(mi.cornell_box()), spp=1); print(os.environ['DRJIT_CACHE_DIR'])")
    t0 = time.time()
    out = subprocess.run([sys.executable, "-c", render], env=env, capture_output=True, text=True, check=True,
                         timeout=600).stdout.split()[-1]
    assert out in dirs  # a released slot, reused
    written = [p for p in Path(out).rglob("*") if p.is_file() and p.stat().st_mtime >= t0 - 1]
    assert written, f"no kernel was cached in {out}"
    # the user's own DRJIT_CACHE_DIR is kept
    mine = subprocess.run([sys.executable, "-c", hold, "0"], env={**env, "DRJIT_CACHE_DIR": str(tmp_path / "mine")},
                          capture_output=True, text=True, check=True).stdout.strip()
    assert mine == str(tmp_path / "mine")
