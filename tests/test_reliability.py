"""Reliability of ``synth generate``: a failing sample, kill -9 during sample writes, disk full and
permission errors, hostile inputs (YAML, paths, meshes, sizes).

Renders are tiny (96 x 60, 4 spp). The kill test runs the real CLI in subprocesses and kills it
while the writer's test hook holds samples before their rename."""

from __future__ import annotations

import errno
import hashlib
import json
import os
from pathlib import Path

import pytest
from synthtest import kill_group, paused_generate, wait_paused
from synthtest import run_synth as synth
from synthtest import tiny_config as write_tiny_config

from synth.cli import main

REPO = Path(__file__).resolve().parent.parent
N_REF = 6




def tree_digest(out: Path) -> dict[str, str]:
    """sha256 of every sample file except meta.json (which holds timings)."""
    return {
        str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted((out / "samples").rglob("*"))
        if p.is_file() and p.name != "meta.json" and ".tmp-" not in str(p)
    }


@pytest.fixture(scope="module")
def tiny_config(tmp_path_factory) -> Path:
    return write_tiny_config(tmp_path_factory.mktemp("cfg") / "tiny.yaml", seed=5, export={"write_normals": False})


@pytest.fixture(scope="module")
def reference(tiny_config, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    synth("generate", "--config", str(tiny_config), "--num", str(N_REF), "--out", str(out), "--workers", "1",
          "--no-progress")
    return out


def assert_no_half_samples(out: Path) -> None:
    for p in (out / "samples").iterdir():
        assert p.name.startswith(".tmp-") or (p / "meta.json").is_file(), f"half-written sample visible: {p}"


# ---------------------------------------------------------------------------------------------
# One bad sample, retries, error files, --resume
# ---------------------------------------------------------------------------------------------


@pytest.mark.render
def test_failed_sample_is_recorded_and_resume_completes_it(reference, tiny_config, tmp_path):
    out = tmp_path / "ds"
    args = ("generate", "--config", str(tiny_config), "--num", "3", "--out", str(out), "--no-progress")
    r = synth(*args, "--workers", "2", "--retries", "1", env_extra={"SYNTH_TEST_FAIL_SAMPLES": "1"}, check=False)
    assert r.returncode == 1, r.stderr
    assert "1 of 3 samples failed" in r.stderr and "000001 after 2 attempt(s): InjectedFailure" in r.stderr, r.stderr
    err = out / "errors" / "000001.txt"
    text = err.read_text()
    assert "Traceback" in text and "InjectedFailure" in text and "SYNTH_TEST_FAIL_SAMPLES" in text
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000", "000002"], "no tmp leftovers"
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == 2
    r = synth(*args, "--workers", "1", "--resume")
    assert not (out / "errors").exists()
    want = {k: v for k, v in tree_digest(reference).items() if k.split("/")[1] in ("000000", "000001", "000002")}
    assert tree_digest(out) == want
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == 3


# ---------------------------------------------------------------------------------------------
# kill -9 during a sample write (the test hook holds the write before its rename), then resume
# ---------------------------------------------------------------------------------------------


def assert_complete_tmp(tmp: Path, reference_sample: Path) -> None:
    """A paused write: the ``.tmp-`` folder exists and holds every file of a sample."""
    assert tmp.parent.name == "samples" and tmp.name.startswith(".tmp-"), tmp
    assert tmp.is_dir(), f"the paused write's folder {tmp} does not exist"
    assert sorted(p.name for p in tmp.iterdir()) == sorted(p.name for p in reference_sample.iterdir())


@pytest.mark.render
def test_kill9_during_writes_then_resume_is_byte_identical(reference, tiny_config, tmp_path):
    """Kill -9 while samples are being written, twice: at the first sample of a fresh run (one
    worker), and at two later samples at once (two pool workers, after samples 0-1 completed).
    Each time the hook proves the kill hit a write: the samples' files are all in their
    ``.tmp-`` folders, not yet renamed. After each kill no half sample is visible; ``--resume``
    then gives the uninterrupted dataset byte for byte."""
    out = tmp_path / "killed"
    common = ["--config", str(tiny_config), "--out", str(out), "--no-progress"]
    ref0 = reference / "samples" / "000000"

    # 1. fresh run, one worker: killed while sample 000000 is in its .tmp- folder
    with paused_generate([*common, "--num", str(N_REF), "--workers", "1"], tmp_path / "pause1") as proc:
        paused = wait_paused(proc, tmp_path / "pause1", 1)
        assert list(paused) == ["000000"]
        assert_complete_tmp(paused["000000"], ref0)
        assert not (out / "samples" / "000000").exists()
        kill_group(proc)
    assert_no_half_samples(out)
    assert paused["000000"].is_dir(), "the killed write leaves its .tmp- folder, never a visible sample"
    assert not [p for p in (out / "samples").iterdir() if not p.name.startswith(".tmp-")]
    r = synth("generate", *common, "--num", str(N_REF), "--workers", "1", check=False)
    assert r.returncode == 1 and "--resume" in r.stderr, "re-running into a dataset without --resume must be refused"

    # 2. resume two samples without the hook (cleans the leftover), then two workers: killed
    #    while both hold a later sample in their .tmp- folders
    synth("generate", *common, "--num", "2", "--workers", "1", "--resume")
    assert not paused["000000"].exists()
    with paused_generate([*common, "--num", str(N_REF), "--workers", "2", "--resume"], tmp_path / "pause2") as proc:
        paused = wait_paused(proc, tmp_path / "pause2", 2)
        assert set(paused) <= {f"{i:06d}" for i in range(2, N_REF)}, paused
        assert len({tmp.name.rsplit("-", 1)[1] for tmp in paused.values()}) == 2, "two worker processes"
        for name, tmp in paused.items():
            assert_complete_tmp(tmp, ref0)
            assert not (out / "samples" / name).exists()
        kill_group(proc)
    assert_no_half_samples(out)
    assert all(tmp.is_dir() for tmp in paused.values())
    assert sorted(p.name for p in (out / "samples").iterdir() if not p.name.startswith(".tmp-")) == ["000000", "000001"]

    # 3. resume to the end
    r = synth("generate", *common, "--num", str(N_REF), "--workers", "1", "--resume")
    assert "done: 6 samples" in r.stdout, r.stdout
    assert not [p for p in (out / "samples").iterdir() if p.name.startswith(".tmp-")]
    assert tree_digest(out) == tree_digest(reference)
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == N_REF
    assert main(["check", str(out)]) == 0


def test_pause_hook_is_inert_without_its_variable(monkeypatch, tmp_path):
    from synth.dataset.writer import pause_before_rename_hook

    monkeypatch.delenv("SYNTH_TEST_PAUSE_BEFORE_RENAME", raising=False)
    pause_before_rename_hook(3, tmp_path / ".tmp-000003-1")  # returns at once
    monkeypatch.setenv("SYNTH_TEST_PAUSE_BEFORE_RENAME", str(tmp_path))
    (tmp_path / "release").touch()
    pause_before_rename_hook(3, tmp_path / ".tmp-000003-1")
    assert (tmp_path / f"paused-000003-{os.getpid()}").read_text() == str(tmp_path / ".tmp-000003-1")


# ---------------------------------------------------------------------------------------------
# Disk full and permission errors (simulated: tests run as root, where chmod blocks nothing)
# ---------------------------------------------------------------------------------------------


@pytest.mark.render
@pytest.mark.parametrize(
    "exc, needles",
    [
        (OSError(errno.ENOSPC, "No space left on device"), ("No space left on device (ENOSPC)", "disk is full")),
        (PermissionError(errno.EACCES, "Permission denied"), ("Permission denied (EACCES)", "permissions")),
    ],
    ids=["disk-full", "permission"],
)
def test_write_errors_are_clear_and_damage_nothing(exc, needles, tiny_config, tmp_path, monkeypatch, capsys):
    from synth.dataset import writer as dataset

    out = tmp_path / "ds"
    common = ["generate", "--config", str(tiny_config), "--out", str(out), "--workers", "1", "--no-progress"]
    assert main([*common, "--num", "1"]) == 0
    before = tree_digest(out)
    real = dataset.write_png_u8

    def failing(path, rgb):
        if "000001" in str(path):
            raise type(exc)(exc.errno, exc.strerror, str(path))
        return real(path, rgb)

    monkeypatch.setattr(dataset, "write_png_u8", failing)
    capsys.readouterr()
    assert main([*common, "--num", "3", "--resume"]) == 1
    err = capsys.readouterr().err
    line = [ln for ln in err.splitlines() if ln.startswith("synth generate: error:")]
    assert line, err
    assert "sample 000001: cannot write" in line[0] and "im0.png" in line[0], line[0]
    for n in needles:
        assert n in line[0], line[0]
    assert "run stopped; 1 complete samples kept" in line[0]
    assert tree_digest(out) == before, "a completed sample was touched"
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000"], "tmp folder not cleaned up"
    assert (out / "errors" / "000001.txt").is_file()
    monkeypatch.setattr(dataset, "write_png_u8", real)
    assert main([*common, "--num", "3", "--resume"]) == 0
    assert not (out / "errors").exists()


def test_out_that_cannot_be_created_is_a_clear_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc = main(["generate", "--num", "1", "--out", str(blocker / "ds"), "--workers", "1", "--no-progress",
               "--set", "rig.resolution_scale=0.05"])
    err = capsys.readouterr().err
    assert rc == 1 and err.startswith("synth generate: error: cannot prepare the dataset folder at") and str(blocker) in err


# ---------------------------------------------------------------------------------------------
# Hostile inputs
# ---------------------------------------------------------------------------------------------


def test_yaml_is_only_ever_safe_loaded():
    offenders = []
    for p in (REPO / "synth").rglob("*.py"):
        text = p.read_text(encoding="utf-8")
        for bad in ("yaml.load(", "yaml.unsafe_load", "yaml.full_load", "Loader=yaml.Loader", "yaml.UnsafeLoader"):
            if bad in text:
                offenders.append(f"{p.relative_to(REPO)}: {bad}")
    assert not offenders, offenders


def test_yaml_python_tags_are_refused(tmp_path, capsys):
    cfg = tmp_path / "evil.yaml"
    cfg.write_text("seed: !!python/object/apply:os.system ['touch /tmp/synth-pwned']\n")
    assert main(["generate", "--config", str(cfg), "--num", "1", "--out", str(tmp_path / "o"), "--dry-run"]) == 2
    assert "not valid YAML" in capsys.readouterr().err
    assert not Path("/tmp/synth-pwned").exists()


def test_paths_are_confined(tmp_path):
    from synth.errors import ConfigError
    from synth.limits import confine_path

    base = tmp_path / "out"
    base.mkdir()
    assert confine_path(base, "meshes/a.ply", "k") == base / "meshes" / "a.ply"
    for bad, needle in (("../escape", "'..'"), ("a/../../escape", "'..'"), ("/etc/passwd", "absolute"),
                        ("~/x", "absolute"), ("", "not a usable"), ("a\x00b", "not a usable")):
        with pytest.raises(ConfigError, match=needle):
            confine_path(base, bad, "scene.mesh_dir")
    (base / "link").symlink_to(tmp_path)  # a symlink inside --out that points outside it
    with pytest.raises(ConfigError, match="outside"):
        confine_path(base, "link/x", "scene.mesh_dir")


def test_table_names_cannot_be_paths(tmp_path, capsys):
    for key in ("rig.camera_qe", "rig.projector.spds"):
        rc = main(["generate", "--num", "1", "--out", str(tmp_path / "o"), "--dry-run", "--set", f"{key}=../../etc/passwd"])
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith(f"synth generate: error: {key}: '../../etc/passwd' is not a table name"), err


@pytest.mark.render
def test_generate_writes_nothing_outside_out(tiny_config, tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (root / "keep.txt").write_text("x")
    assert main(["generate", "--config", str(tiny_config), "--num", "1", "--out", str(root / "a" / ".." / "ds"),
                 "--workers", "1", "--no-progress"]) == 0
    assert sorted(p.name for p in root.iterdir()) == ["a", "ds", "keep.txt"] or \
        sorted(p.name for p in root.iterdir()) == ["ds", "keep.txt"]


def _ply_header(n_vertices: int, n_faces: int) -> bytes:
    return (f"ply\nformat binary_little_endian 1.0\nelement vertex {n_vertices}\nproperty float x\n"
            f"property float y\nproperty float z\nelement face {n_faces}\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode()


def test_mesh_files_are_checked(tmp_path):
    import trimesh

    from synth.limits import MeshFileError, check_mesh_file

    good = tmp_path / "box.ply"
    trimesh.creation.box().export(good)
    assert len(check_mesh_file(good).faces) == 12
    with pytest.raises(MeshFileError, match="larger than"):
        check_mesh_file(good, max_bytes=100)
    with pytest.raises(MeshFileError, match="faces, more than"):
        check_mesh_file(good, max_faces=10)
    bomb = tmp_path / "bomb.ply"  # a tiny file that declares 10^9 faces: refused before parsing
    bomb.write_bytes(_ply_header(3, 10**9) + b"\0" * 64)
    with pytest.raises(MeshFileError, match="declares 1000000000 faces"):
        check_mesh_file(bomb)
    stl = tmp_path / "trunc.stl"
    stl.write_bytes(b"\0" * 80 + (1000).to_bytes(4, "little") + b"\0" * 100)
    with pytest.raises(MeshFileError, match="binary STL declares 1000 faces"):
        check_mesh_file(stl)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x89PNG not a mesh at all" * 10)
    with pytest.raises(MeshFileError, match="not a PLY"):
        check_mesh_file(garbage)
    broken = tmp_path / "broken.ply"
    broken.write_bytes(_ply_header(3, 1) + b"\0" * 5)
    with pytest.raises(MeshFileError, match=str(broken)):
        check_mesh_file(broken)
    nan = tmp_path / "nan.obj"
    nan.write_text("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(MeshFileError, match="non-finite"):
        check_mesh_file(nan)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(MeshFileError):
        check_mesh_file(empty)
    with pytest.raises(MeshFileError, match="unsupported mesh suffix"):
        check_mesh_file(tmp_path / "x.blend")
    with pytest.raises(MeshFileError, match="cannot read"):
        check_mesh_file(tmp_path / "missing.ply")


def test_memory_estimate_is_shown_and_huge_runs_are_refused(tmp_path, capsys):
    out = str(tmp_path / "o")
    assert main(["generate", "--num", "2", "--out", out, "--dry-run", "--workers", "2"]) == 0
    plan = capsys.readouterr().out
    assert "memory ~" in plan and "per worker x 2" in plan and "physical" in plan
    rc = main(["generate", "--num", "1", "--out", out, "--dry-run", "--set", "rig.camera.width_px=16384",
               "--set", "rig.camera.height_px=16384", "--set", "rig.resolution_scale=1", "--set", "render.ambient_spp=4096"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("synth generate: error: render.ambient_spp") and "GiB" in err, err
    assert not Path(out).exists()


def test_memory_model_bounds_its_calibration():
    from synth.limits import MEMORY_CALIBRATION, render_peak_bytes

    for w, h, p, a, mib in MEMORY_CALIBRATION:
        est = render_peak_bytes(w, h, p, a) / 2**20
        assert mib * 0.95 <= est <= mib * 1.3, (w, h, p, a, mib, est)


def test_injected_failure_hook_is_inert_without_its_variable(monkeypatch):
    from synth.dataset.writer import InjectedFailure, injected_failure_hook

    monkeypatch.delenv("SYNTH_TEST_FAIL_SAMPLES", raising=False)
    injected_failure_hook(1)
    monkeypatch.setenv("SYNTH_TEST_FAIL_SAMPLES", "3, 11")
    injected_failure_hook(1)
    with pytest.raises(InjectedFailure):
        injected_failure_hook(11)
