"""Every subcommand against hostile inputs: one line on stderr, the right exit code, no
traceback, and nothing left behind.

One tiny real dataset (3 samples, 96x60 renders) and one 1-step training run are made once for
the module; every case works on its own copy (``Workspace``), corrupts one thing in it and runs
``synth.cli.main`` in this process with ``capfd``, which also catches what C libraries (libpng,
OpenEXR) print on the file descriptors. For each case it asserts

* the exit code: 2 for a user error (arguments, config, input files), 1 for a runtime error
  (an output the storage refuses);
* exactly one non-empty line on stderr, naming the file or key (the case's ``needle``), and no
  ``Traceback`` nor ``internal error`` anywhere;
* no partial output: the workspace holds exactly the entries it held before the run (no output
  folder, no ``.tmp-*`` leftovers; a refused output never appears, even half).

The classes, crossed with every command that reads or writes such a thing: bytes that are not
UTF-8; a folder where a file is expected and a file where a folder is expected; outputs that
cannot be written (a path through a regular file, /proc, a read-only folder when not root);
empty files; truncated and corrupt files of every format of a sample (PNG, PFM, EXR, JSON, YAML,
calib.txt, split lists, the checkpoint), ``meta.json`` and ``dataset.json`` included; NaN and huge
values (config, CLI numbers, calib.txt, GT).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from synth.cli import main

pytestmark = pytest.mark.render

UNDECODABLE = b"\xff\xfe\x00\x81 not UTF-8 \xc3\x28\n"
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0


@pytest.fixture(scope="module")
def world(tiny_world) -> dict[str, Path]:
    """The session's tiny dataset (3 samples, one per split), its config and a 1-step run."""
    return tiny_world


@dataclass
class Workspace:
    """A fresh folder per case with copies of the world's inputs (made on first use)."""

    root: Path
    world: dict[str, Path]
    made: dict[str, Path] = field(default_factory=dict)

    def _copy(self, name: str) -> Path:
        if name not in self.made:
            src = self.world[name]
            dst = self.root / src.name
            shutil.copytree(src, dst, symlinks=True) if src.is_dir() else shutil.copy2(src, dst)
            self.made[name] = dst
        return self.made[name]

    @property
    def ds(self) -> Path:
        return self._copy("ds")

    @property
    def sample(self) -> Path:
        return self.ds / "samples" / "000000"

    @property
    def cfg(self) -> Path:
        return self._copy("cfg")

    @property
    def run(self) -> Path:
        return self._copy("run")

    @property
    def scene(self) -> Path:
        p = self.root / "scene.yaml"
        if not p.exists():
            shutil.copy2(self.world["ds"] / "samples" / "000000" / "scene.yaml", p)
        return p

    @property
    def blocker(self) -> Path:
        """A regular file: a path through it cannot be created, even by root."""
        p = self.root / "blocker"
        if not p.exists():
            p.write_text("a file, not a folder\n")
        return p

    @property
    def out(self) -> Path:
        return self.root / "out"

    def file(self, name: str, data: bytes) -> Path:
        p = self.root / name
        p.write_bytes(data)
        return p


def undecodable(p: Path) -> Path:
    p.unlink()
    p.write_bytes(UNDECODABLE)
    return p


def empty(p: Path) -> Path:
    p.unlink()
    p.write_bytes(b"")
    return p


def truncated(p: Path) -> Path:
    data = p.read_bytes()
    p.unlink()
    p.write_bytes(data[: max(1, len(data) // 2)])
    return p


def folder(p: Path) -> Path:
    """Replace a file by a folder of the same name."""
    p.unlink()
    p.mkdir()
    (p / "x").write_text("x")
    return p


def nan_disparity(p: Path) -> Path:
    """A row of NaN in a PFM (written by hand: synth's writer refuses NaN)."""
    from synth.io import read_pfm

    d = read_pfm(p)
    d[d.shape[0] // 2, :] = np.nan
    p.unlink()
    p.write_bytes(f"Pf\n{d.shape[1]} {d.shape[0]}\n-1.0\n".encode() + np.ascontiguousarray(d[::-1], "<f4").tobytes())
    return p


def edit_text(p: Path, old: str, new: str) -> Path:
    text = p.read_text()
    assert old in text, (p, old)
    p.unlink()
    p.write_text(text.replace(old, new, 1))
    return p


def then(_effect: object, argv: list[str]) -> list[str]:
    """``argv``, once ``_effect`` (the corruption, evaluated first as an argument) is done."""
    return argv


def each(w: Workspace, name: str, corrupt: Callable[[Path], Path]) -> list[Path]:
    """Corrupt ``name`` in every sample of the workspace's dataset."""
    return [corrupt(f / name) for f in sorted((w.ds / "samples").iterdir()) if f.name.isdigit()]


def fit_captures(w: Workspace, raw: Callable[[Path], Path] | None = None, text: bytes | None = None) -> Path:
    """A captures folder for ``synth fit`` (two capped-lens frames of the tiny config's 96x60
    camera), with its first frame corrupted by ``raw`` or its captures.yaml replaced by ``text``."""
    import cv2

    d = w.root / "caps"
    (d / "raw").mkdir(parents=True)
    caps = []
    for i in range(2):
        cv2.imwrite(str(d / "raw" / f"dark_{i}.png"), np.full((60, 96), 16, np.uint16))
        caps.append(f"  - {{name: dark_{i}, kind: dark, group: reference, exposure_s: 0.01, raw: raw/dark_{i}.png}}")
    (d / "captures.yaml").write_bytes(text if text is not None else (
        "width_px: 96\nheight_px: 60\nprojector_width_px: 1280\nprojector_height_px: 720\ncaptures:\n"
        + "\n".join(caps) + "\n").encode())
    if raw is not None:
        raw(d / "raw" / "dark_0.png")
    return d


# Each case: (id, argv from a workspace, exit code, needle in stderr). The workspace is made
# fresh for every case; the argv function corrupts what it needs before returning.
Case = tuple[str, Callable[[Workspace], list[str]], int, str]

GEN = ["--num", "1", "--workers", "1", "--no-progress"]


def _gen_resume(w: Workspace) -> list[str]:
    return ["generate", "--resume", "--out", str(w.ds), "--num", "3", "--workers", "1", "--no-progress"]


CASES: list[Case] = [
    # ---- generate: config files, values, outputs, a dataset to resume
    ("generate-config-undecodable", lambda w: ["generate", "--config", str(undecodable(w.cfg)), "--out", str(w.out), *GEN, "--dry-run"], 2, "tiny.yaml: not UTF-8"),
    ("generate-config-folder", lambda w: ["generate", "--config", str(w.root), "--out", str(w.out), *GEN], 2, "is a folder"),
    ("generate-config-empty", lambda w: ["generate", "--config", str(empty(w.cfg)), "--out", str(w.out), *GEN], 2, "tiny.yaml: empty"),
    ("generate-config-truncated", lambda w: ["generate", "--config", str(w.file("t.yaml", b"rig:\n  resolution_scale: [0.05,\n")), "--out", str(w.out), *GEN], 2, "t.yaml: not valid YAML"),
    ("generate-config-nan", lambda w: ["generate", "--config", str(w.file("n.yaml", b"rig: {resolution_scale: .nan}\n")), "--out", str(w.out), *GEN], 2, "rig.resolution_scale"),
    ("generate-set-huge", lambda w: ["generate", "--config", str(w.cfg), "--set", "render.projector_spp=1e308", "--out", str(w.out), *GEN], 2, "--set render.projector_spp=1e308"),
    ("generate-num-not-int", lambda w: ["generate", "--num", "many", "--out", str(w.out)], 2, "--num"),
    ("generate-out-through-file", lambda w: ["generate", "--config", str(w.cfg), "--out", str(w.blocker / "ds"), *GEN], 1, "blocker"),
    ("generate-out-is-file", lambda w: ["generate", "--config", str(w.cfg), "--out", str(w.blocker), *GEN], 2, "blocker"),
    ("generate-out-proc", lambda w: ["generate", "--config", str(w.cfg), "--out", "/proc/synth-hostile/ds", *GEN], 1, "/proc/synth-hostile"),
    ("generate-resume-meta-undecodable", lambda w: (undecodable(w.sample / "meta.json"), _gen_resume(w))[1], 2, "000000/meta.json: not UTF-8"),
    ("generate-resume-meta-truncated", lambda w: (truncated(w.sample / "meta.json"), _gen_resume(w))[1], 2, "000000/meta.json: not valid JSON"),
    ("generate-resume-dataset-json-empty", lambda w: (empty(w.ds / "dataset.json"), _gen_resume(w))[1], 2, "dataset.json: empty"),
    ("generate-resume-dataset-json-folder", lambda w: (folder(w.ds / "dataset.json"), _gen_resume(w))[1], 2, "dataset.json: is a folder"),
    ("generate-resume-config-undecodable", lambda w: (undecodable(w.ds / "config.yaml"), _gen_resume(w))[1], 2, "config.yaml: not UTF-8"),
    ("generate-resume-scene-truncated", lambda w: (truncated(w.sample / "scene.yaml"), _gen_resume(w))[1], 2, "000000/scene.yaml"),
    # ---- render: the scene, the config, the output
    ("render-scene-undecodable", lambda w: ["render", str(undecodable(w.scene)), "--config", str(w.cfg), "--out", str(w.out)], 2, "scene.yaml: not UTF-8"),
    ("render-scene-folder", lambda w: ["render", str(w.root), "--config", str(w.cfg), "--out", str(w.out)], 2, "is a folder"),
    ("render-scene-empty", lambda w: ["render", str(empty(w.scene)), "--config", str(w.cfg), "--out", str(w.out)], 2, "scene.yaml: empty"),
    ("render-scene-truncated", lambda w: ["render", str(truncated(w.scene)), "--config", str(w.cfg), "--out", str(w.out)], 2, "scene.yaml"),
    ("render-config-undecodable", lambda w: ["render", str(w.scene), "--config", str(undecodable(w.cfg)), "--out", str(w.out)], 2, "tiny.yaml: not UTF-8"),
    ("render-out-through-file", lambda w: ["render", str(w.scene), "--config", str(w.cfg), "--out", str(w.blocker / "s")], 1, "blocker"),
    ("render-out-exists", lambda w: ["render", str(w.scene), "--config", str(w.cfg), "--out", str(w.blocker)], 2, "already exists"),
    # ---- fit: the captures folder and its files, the config, the outputs
    ("fit-captures-undecodable", lambda w: ["fit", str(fit_captures(w, text=UNDECODABLE)), "--config", str(w.cfg), "--out", str(w.out)], 2, "captures.yaml: not UTF-8"),
    ("fit-captures-empty", lambda w: ["fit", str(fit_captures(w, text=b"")), "--config", str(w.cfg), "--out", str(w.out)], 2, "captures.yaml"),
    ("fit-captures-folder", lambda w: ["fit", str(folder(fit_captures(w) / "captures.yaml").parent), "--config", str(w.cfg), "--out", str(w.out)], 2, "captures.yaml"),
    ("fit-raw-truncated", lambda w: ["fit", str(fit_captures(w, truncated)), "--config", str(w.cfg), "--out", str(w.out)], 2, "capture dark_0"),
    ("fit-raw-empty", lambda w: ["fit", str(fit_captures(w, empty)), "--config", str(w.cfg), "--out", str(w.out)], 2, "capture dark_0"),
    ("fit-raw-folder", lambda w: ["fit", str(fit_captures(w, folder)), "--config", str(w.cfg), "--out", str(w.out)], 2, "capture dark_0"),
    ("fit-path-is-file", lambda w: ["fit", str(w.blocker), "--out", str(w.out)], 2, "blocker"),
    ("fit-out-inside-input", lambda w: ["fit", str(fit_captures(w)), "--config", str(w.cfg), "--out", str(w.root / "caps" / "fit")], 2, "lies inside the input"),
    ("fit-protocol-config-nan", lambda w: ["fit", "protocol", "--config", str(w.file("n.yaml", b"rig: {resolution_scale: .nan}\n")), "--out", str(w.out)], 2, "rig.resolution_scale"),
    ("fit-protocol-out-is-file", lambda w: ["fit", "protocol", "--out", str(w.blocker)], 2, "blocker"),
    ("fit-protocol-out-through-file", lambda w: ["fit", "protocol", "--out", str(w.blocker / "p")], 1, "blocker"),
    ("fit-simulate-out-proc", lambda w: ["fit", "simulate", "--config", str(w.cfg), "--out", "/proc/synth-hostile/s"], 1, "/proc/synth-hostile"),
    ("fit-simulate-config-undecodable", lambda w: ["fit", "simulate", "--config", str(undecodable(w.cfg)), "--out", str(w.out)], 2, "tiny.yaml: not UTF-8"),
    # ---- pattern
    ("pattern-config-undecodable", lambda w: ["pattern", "--config", str(undecodable(w.cfg)), "--out", str(w.out)], 2, "tiny.yaml: not UTF-8"),
    ("pattern-config-folder", lambda w: ["pattern", "--config", str(w.root), "--out", str(w.out)], 2, "is a folder"),
    ("pattern-config-empty", lambda w: ["pattern", "--config", str(empty(w.cfg)), "--out", str(w.out)], 2, "tiny.yaml: empty"),
    ("pattern-out-through-file", lambda w: ["pattern", "--config", str(w.cfg), "--out", str(w.blocker / "p")], 1, "blocker"),
    ("pattern-out-is-file", lambda w: ["pattern", "--config", str(w.cfg), "--out", str(w.blocker)], 2, "blocker"),
    # ---- ppn: two images
    ("ppn-left-undecodable", lambda w: ["ppn", str(w.file("l.png", UNDECODABLE)), str(w.sample / "im1.png"), "--out", str(w.out)], 2, "l.png"),
    ("ppn-left-folder", lambda w: ["ppn", str(w.root), str(w.sample / "im1.png"), "--out", str(w.out)], 2, "is a folder"),
    ("ppn-left-empty", lambda w: ["ppn", str(w.file("l.png", b"")), str(w.sample / "im1.png"), "--out", str(w.out)], 2, "l.png: empty"),
    ("ppn-left-truncated", lambda w: ["ppn", str(truncated(w.sample / "im0.png")), str(w.sample / "im1.png"), "--out", str(w.out)], 2, "im0.png"),
    ("ppn-out-through-file", lambda w: ["ppn", str(w.sample / "im0.png"), str(w.sample / "im1.png"), "--out", str(w.blocker / "o")], 1, "blocker"),
    ("ppn-min-modulation-nan", lambda w: ["ppn", str(w.sample / "im0.png"), str(w.sample / "im1.png"), "--out", str(w.out), "--min-modulation", "nan"], 2, "min_modulation"),
    # ---- graycode: everything refused before the first render
    ("graycode-scene-undecodable", lambda w: ["graycode", str(undecodable(w.scene)), "--config", str(w.cfg), "--out", str(w.out)], 2, "scene.yaml: not UTF-8"),
    ("graycode-sweep-unknown-key", lambda w: ["graycode", str(w.scene), "--config", str(w.cfg), "--out", str(w.out), "--sweep", "exposure=0.01"], 2, "valid keys: albedo"),
    ("graycode-sweep-nan", lambda w: ["graycode", str(w.scene), "--config", str(w.cfg), "--out", str(w.out), "--sweep", "exposure_s=nan"], 2, "exposure_s"),
    ("graycode-sweep-bad-value", lambda w: ["graycode", str(w.scene), "--config", str(w.cfg), "--out", str(w.out), "--sweep", "exposure_s=-1"], 2, "exposure_s"),
    ("graycode-out-through-file", lambda w: ["graycode", str(w.scene), "--config", str(w.cfg), "--out", str(w.blocker / "g")], 1, "blocker"),
    ("graycode-out-not-empty", lambda w: ["graycode", str(w.scene), "--config", str(w.cfg), "--out", str(w.root)], 2, "not empty"),
    # ---- check
    ("check-dataset-is-file", lambda w: ["check", str(w.blocker)], 2, "blocker"),
    ("check-dataset-json-undecodable", lambda w: then(undecodable(w.ds / "dataset.json"), ["check", str(w.ds)]), 2, "dataset.json: not UTF-8"),
    ("check-dataset-json-folder", lambda w: then(folder(w.ds / "dataset.json"), ["check", str(w.ds)]), 2, "dataset.json: is a folder"),
    # ---- eval: GT files, predictions, the result file
    ("eval-disp-truncated", lambda w: then(each(w, "disp0.pfm", truncated), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "disp0.pfm"),
    ("eval-disp-folder", lambda w: then(each(w, "disp0.pfm", folder), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "disp0.pfm: is a folder"),
    ("eval-disp-empty", lambda w: then(each(w, "disp0.pfm", empty), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "disp0.pfm: empty"),
    ("eval-mask-truncated", lambda w: then(each(w, "mask0nocc.png", truncated), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "mask0nocc.png"),
    ("eval-split-undecodable", lambda w: then(undecodable(w.ds / "splits" / "train.txt"), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "train.txt: not UTF-8"),
    ("eval-split-empty", lambda w: then(empty(w.ds / "splits" / "train.txt"), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "empty"),
    ("eval-calib-undecodable", lambda w: then(each(w, "calib.txt", undecodable), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "calib.txt: not UTF-8"),
    ("eval-image-truncated", lambda w: then(each(w, "im0.png", truncated), ["eval", str(w.ds), "--method", "sgbm", "--split", "train"]), 2, "im0.png"),
    ("eval-ppn-truncated", lambda w: then(each(w, "ppn1.png", truncated), ["eval", str(w.ds), "--method", "sgbm", "--input", "ppn", "--split", "train"]), 2, "ppn1.png"),
    ("eval-dataset-is-file", lambda w: ["eval", str(w.blocker), "--method", "sgbm"], 2, "blocker"),
    ("eval-pred-is-file", lambda w: ["eval", str(w.ds), "--pred", str(w.blocker)], 2, "blocker"),
    ("eval-pred-truncated", lambda w: then(each(w, "disp0.pfm", truncated), ["eval", str(w.ds), "--split", "train", "--pred", str(w.ds)]), 2, "disp0.pfm"),
    ("eval-json-through-file", lambda w: ["eval", str(w.ds), "--method", "sgbm", "--split", "train", "--json", str(w.blocker / "r.json")], 1, "blocker"),
    ("eval-json-is-folder", lambda w: ["eval", str(w.ds), "--method", "sgbm", "--split", "train", "--json", str(w.root)], 2, "is a folder"),
    ("eval-max-disp-nan", lambda w: ["eval", str(w.ds), "--method", "sgbm", "--max-disp", "nan"], 2, "--max-disp"),
    # ---- export
    ("export-image-truncated", lambda w: then(truncated(w.sample / "im0.png"), ["export", str(w.ds), "--out", str(w.out)]), 2, "im0.png: truncated"),
    ("export-disp-truncated", lambda w: then(truncated(w.sample / "disp1.pfm"), ["export", str(w.ds), "--out", str(w.out)]), 2, "disp1.pfm"),
    ("export-image-folder", lambda w: then(folder(w.sample / "im1.png"), ["export", str(w.ds), "--out", str(w.out), "--copy"]), 2, "im1.png: is a folder"),
    ("export-split-undecodable", lambda w: then(undecodable(w.ds / "splits" / "val.txt"), ["export", str(w.ds), "--out", str(w.out)]), 2, "val.txt: not UTF-8"),
    ("export-dataset-is-file", lambda w: ["export", str(w.blocker), "--out", str(w.out)], 2, "blocker"),
    ("export-out-through-file", lambda w: ["export", str(w.ds), "--out", str(w.blocker / "sf")], 1, "blocker"),
    ("export-out-other-folder", lambda w: ["export", str(w.ds), "--out", str(w.root)], 2, "not empty"),
    ("export-scale-nan", lambda w: ["export", str(w.ds), "--out", str(w.out), "--scale", "nan"], 2, "--scale"),
    ("export-scale-huge", lambda w: ["export", str(w.ds), "--out", str(w.out), "--scale", "1e308"], 2, "--scale"),
    ("export-crop-huge", lambda w: ["export", str(w.ds), "--out", str(w.out), "--crop", "100000", "100000"], 2, "--crop"),
    # ---- pointcloud
    ("pointcloud-calib-undecodable", lambda w: then(undecodable(w.sample / "calib.txt"), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "calib.txt: not UTF-8"),
    ("pointcloud-calib-empty", lambda w: then(empty(w.sample / "calib.txt"), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "calib.txt: empty"),
    ("pointcloud-calib-nan", lambda w: then(edit_text(w.sample / "calib.txt", "baseline=", "baseline=nan\nx="), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "baseline"),
    ("pointcloud-calib-huge", lambda w: then(edit_text(w.sample / "calib.txt", "doffs=", "doffs=1e999\nx="), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "doffs"),
    ("pointcloud-disp-truncated", lambda w: then(truncated(w.sample / "disp0.pfm"), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "disp0.pfm"),
    ("pointcloud-image-truncated", lambda w: then(truncated(w.sample / "im0.png"), ["pointcloud", str(w.sample), "--out", str(w.out / "x.ply")]), 2, "im0.png"),
    ("pointcloud-mask-empty", lambda w: then(empty(w.sample / "mask0nocc.png"), ["pointcloud", str(w.sample), "--masks", "nocc", "--out", str(w.out / "x.ply")]), 2, "mask0nocc.png: empty"),
    ("pointcloud-pred-folder", lambda w: ["pointcloud", str(w.sample), "--pred", str(w.root), "--out", str(w.out / "x.ply")], 2, "is a folder"),
    ("pointcloud-pred-undecodable", lambda w: ["pointcloud", str(w.sample), "--pred", str(w.file("p.pfm", UNDECODABLE)), "--out", str(w.out / "x.ply")], 2, "p.pfm"),
    ("pointcloud-sample-is-file", lambda w: ["pointcloud", str(w.blocker), "--out", str(w.out / "x.ply")], 2, "blocker"),
    ("pointcloud-out-through-file", lambda w: ["pointcloud", str(w.sample), "--out", str(w.blocker / "x.ply")], 1, "blocker"),
    ("pointcloud-out-is-folder", lambda w: ["pointcloud", str(w.sample), "--out", str(w.root)], 2, "is a folder"),
    ("pointcloud-error-max-inf", lambda w: ["pointcloud", str(w.sample), "--pred", str(w.sample / "disp0.pfm"), "--error-max-mm", "inf", "--out", str(w.out / "x.ply")], 2, "--error-max-mm"),
    # ---- stats
    ("stats-scene-undecodable", lambda w: then(undecodable(w.sample / "scene.yaml"), ["stats", str(w.ds)]), 2, "scene.yaml: not UTF-8"),
    ("stats-disp-truncated", lambda w: then(truncated(w.sample / "disp0.pfm"), ["stats", str(w.ds)]), 2, "disp0.pfm"),
    ("stats-depth-truncated", lambda w: then(truncated(w.sample / "depth0.exr"), ["stats", str(w.ds)]), 2, "depth0.exr: truncated or corrupt"),
    ("stats-depth-empty", lambda w: then(empty(w.sample / "depth0.exr"), ["stats", str(w.ds)]), 2, "depth0.exr: empty"),
    ("stats-dataset-is-file", lambda w: ["stats", str(w.blocker)], 2, "blocker"),
    ("stats-out-through-file", lambda w: ["stats", str(w.ds), "--out", str(w.blocker / "st")], 1, "blocker"),
    ("stats-network-max-nan", lambda w: ["stats", str(w.ds), "--network-max-disp", "nan"], 2, "--network-max-disp"),
    # ---- sweep: the source is checked before anything is written or linked
    ("sweep-gt-disp-truncated", lambda w: then(truncated(w.sample / "disp1.pfm"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0,0.1", "--out", str(w.out), "--no-progress"]), 2, "disp1.pfm"),
    ("sweep-gt-disp-nan", lambda w: then(nan_disparity(w.sample / "disp1.pfm"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "NaN"),
    ("sweep-mask-empty", lambda w: then(empty(w.sample / "mask1lit.png"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "mask1lit.png"),
    ("sweep-normal-truncated", lambda w: then(truncated(w.sample / "normal1.exr"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "normal1.exr"),
    ("sweep-pass-truncated", lambda w: then(truncated(w.sample / "proj0.exr"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "proj0.exr"),
    ("sweep-depth-empty", lambda w: then(empty(w.sample / "depth1.exr"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "depth1.exr"),
    ("sweep-calib-undecodable", lambda w: then(undecodable(w.sample / "calib.txt"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "calib.txt"),
    ("sweep-meta-undecodable", lambda w: then(undecodable(w.sample / "meta.json"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "meta.json"),
    ("sweep-scene-empty", lambda w: then(empty(w.sample / "scene.yaml"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "scene.yaml"),
    ("sweep-dataset-json-truncated", lambda w: then(truncated(w.ds / "dataset.json"), ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.out), "--no-progress"]), 2, "dataset.json: not valid JSON"),
    ("sweep-dataset-is-file", lambda w: ["sweep", str(w.blocker), "--set", "sensor.crosstalk=0.1", "--out", str(w.out)], 2, "blocker"),
    ("sweep-grid-undecodable", lambda w: ["sweep", str(w.ds), "--grid", str(w.file("g.yaml", UNDECODABLE)), "--out", str(w.out)], 2, "g.yaml: not UTF-8"),
    ("sweep-grid-folder", lambda w: ["sweep", str(w.ds), "--grid", str(w.root), "--out", str(w.out)], 2, "is a folder"),
    ("sweep-grid-empty", lambda w: ["sweep", str(w.ds), "--grid", str(w.file("g.yaml", b"")), "--out", str(w.out)], 2, "g.yaml"),
    ("sweep-value-nan", lambda w: ["sweep", str(w.ds), "--set", "sensor.crosstalk=.nan", "--out", str(w.out), "--no-progress"], 2, "crosstalk"),
    ("sweep-out-through-file", lambda w: ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.blocker / "sw"), "--no-progress"], 1, "blocker"),
    ("sweep-out-is-file", lambda w: ["sweep", str(w.ds), "--set", "sensor.crosstalk=0.1", "--out", str(w.blocker), "--no-progress"], 2, "blocker"),
    # ---- train: data, options, the run folder, the checkpoint
    ("train-dataset-is-file", lambda w: ["train", "--dataset", str(w.blocker), "--out", str(w.out), "--no-progress"], 2, "blocker"),
    ("train-split-undecodable", lambda w: then(undecodable(w.ds / "splits" / "train.txt"), ["train", "--dataset", str(w.ds), "--out", str(w.out), "--no-progress"]), 2, "train.txt: not UTF-8"),
    ("train-disp-truncated", lambda w: then(each(w, "disp0.pfm", truncated), ["train", "--dataset", str(w.ds), "--out", str(w.out), "--steps", "1", "--batch", "1", "--crop", "32", "64", "--no-progress"]), 2, "disp0.pfm"),
    ("train-image-empty", lambda w: then(each(w, "im1.png", empty), ["train", "--dataset", str(w.ds), "--out", str(w.out), "--steps", "1", "--batch", "1", "--crop", "32", "64", "--no-progress"]), 2, "im1.png: empty"),
    ("train-model-kwargs-unknown", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.out), "--model-kwargs", '{"foo": 1}', "--no-progress"], 2, "foo"),
    ("train-model-kwargs-not-json", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.out), "--model-kwargs", "{foo", "--no-progress"], 2, "--model-kwargs"),
    ("train-lr-nan", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.out), "--lr", "nan", "--no-progress"], 2, "lr"),
    ("train-crop-huge", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.out), "--crop", "100000", "100000", "--steps", "1", "--no-progress"], 2, "crop"),
    ("train-out-through-file", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.blocker / "run"), "--steps", "1", "--no-progress"], 1, "blocker"),
    ("train-out-is-file", lambda w: ["train", "--dataset", str(w.ds), "--out", str(w.blocker), "--no-progress"], 2, "blocker"),
    ("train-resume-checkpoint-truncated", lambda w: then(truncated(w.run / "checkpoint.pth"), ["train", "--out", str(w.run), "--resume", "--no-progress"]), 2, "checkpoint.pth"),
    ("train-resume-checkpoint-empty", lambda w: then(empty(w.run / "checkpoint.pth"), ["train", "--out", str(w.run), "--resume", "--no-progress"]), 2, "checkpoint.pth"),
    ("train-resume-checkpoint-folder", lambda w: then(folder(w.run / "checkpoint.pth"), ["train", "--out", str(w.run), "--resume", "--no-progress"]), 2, "checkpoint.pth: is a folder"),
    ("train-resume-changed-option", lambda w: ["train", "--out", str(w.run), "--resume", "--lr", "0.1", "--no-progress"], 2, "--lr"),
    # ---- preview
    ("preview-meta-undecodable", lambda w: then(undecodable(w.sample / "meta.json"), ["preview", str(w.ds)]), 2, "meta.json: not UTF-8"),
    ("preview-disp-truncated", lambda w: then(truncated(w.sample / "disp0.pfm"), ["preview", str(w.ds)]), 2, "disp0.pfm"),
    ("preview-ppn-truncated", lambda w: then(truncated(w.sample / "ppn0.exr"), ["preview", str(w.ds)]), 2, "ppn0.exr"),
    ("preview-image-empty", lambda w: then(empty(w.sample / "im1.png"), ["preview", str(w.sample)]), 2, "im1.png: empty"),
    ("preview-mask-truncated", lambda w: then(truncated(w.sample / "mask0lit.png"), ["preview", str(w.ds)]), 2, "mask0lit.png"),
    ("preview-scene-undecodable", lambda w: then(undecodable(w.sample / "scene.yaml"), ["preview", str(w.ds)]), 2, "scene.yaml: not UTF-8"),
    ("preview-path-is-file", lambda w: ["preview", str(w.blocker)], 2, "blocker"),
    ("preview-out-through-file", lambda w: ["preview", str(w.ds), "--out", str(w.blocker / "pv")], 1, "blocker"),
    ("preview-out-proc", lambda w: ["preview", str(w.ds), "--out", "/proc/synth-hostile/pv"], 1, "/proc/synth-hostile"),
]

if not IS_ROOT:  # permissions hold only for other users; the cases above also fail for root
    def _read_only(w: Workspace) -> Path:
        d = w.root / "ro"
        d.mkdir()
        d.chmod(0o555)
        return d

    CASES += [
        ("generate-out-read-only", lambda w: ["generate", "--config", str(w.cfg), "--out", str(_read_only(w) / "ds"), *GEN], 1, "Permission denied"),
        ("export-out-read-only", lambda w: ["export", str(w.ds), "--out", str(_read_only(w) / "sf")], 1, "Permission denied"),
        ("preview-out-read-only", lambda w: ["preview", str(w.ds), "--out", str(_read_only(w) / "pv")], 1, "Permission denied"),
        ("stats-out-read-only", lambda w: ["stats", str(w.ds), "--out", str(_read_only(w) / "st")], 1, "Permission denied"),
        ("train-out-read-only", lambda w: ["train", "--dataset", str(w.ds), "--out", str(_read_only(w) / "r"), "--steps", "1", "--no-progress"], 1, "Permission denied"),
    ]


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_hostile_input_fails_cleanly(case: Case, world, tmp_path, capfd) -> None:
    name, make_argv, want_rc, needle = case
    w = Workspace(tmp_path / "w", world)
    w.root.mkdir()
    argv = make_argv(w)
    assert argv, name
    before = tree(w.root)
    capfd.readouterr()
    try:
        rc = main(argv)
    finally:
        for p in w.root.rglob("*"):  # let pytest clean up read-only folders
            if p.is_dir() and not p.is_symlink():
                p.chmod(0o755)
    out, err = capfd.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in out + err, err
    assert "internal error" not in err, err
    assert len(lines) == 1, f"{name}: expected one line on stderr, got:\n{err}"
    assert lines[0].startswith(f"synth {argv[0]}: error: "), lines[0]
    assert rc == want_rc, f"{name}: exit {rc}, expected {want_rc}: {lines[0]}"
    assert needle in lines[0], f"{name}: {needle!r} not in {lines[0]!r}"
    after = tree(w.root)
    assert after == before, f"{name}: left behind {sorted(after - before)}, removed {sorted(before - after)}"


def test_the_table_covers_every_command_and_class() -> None:
    """Every subcommand (but ``study``, which is built from generate/sweep/train and takes
    minutes) appears, and every class of hostile input appears in the table."""
    from synth.cli import command_names

    used = {c[0].split("-")[0] for c in CASES}
    assert set(command_names()) - used == {"study"}
    ids = " ".join(c[0] for c in CASES)
    for cls in ("undecodable", "folder", "is-file", "through-file", "proc", "empty", "truncated", "nan", "huge",
                "meta", "dataset-json", "checkpoint", "depth", "calib", "split", "pass", "ppn", "mask", "image", "scene",
                "grid", "normal"):
        assert cls in ids, cls
