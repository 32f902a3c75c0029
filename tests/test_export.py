"""``synth export --layout sceneflow``: found by the SceneFlow glob, disparity substitution lands
on our PFMs. The glob and substitutions of RAFT-Stereo / IGEV's ``SceneFlowDatasets._add_things``
are restated below in our own words. Their real loaders can be run against an export with
``python -m synth.train.upstream_check`` where a mirror of their repositories is at hand (their
code is never part of this repository)."""

from __future__ import annotations

import json
import os
from glob import glob
from pathlib import Path

import numpy as np
import pytest

from synth.cli import main
from synth.io import read_pfm, write_pfm, write_png_u8

SPLITS = {"train": [0, 2, 3], "val": [1], "test": [4]}


@pytest.fixture()
def fake_dataset(tmp_path):
    """A dataset root with the generate layout (no render needed for the export logic)."""
    root = tmp_path / "ds"
    rng = np.random.default_rng(0)
    (root / "splits").mkdir(parents=True)
    for split, idx in SPLITS.items():
        lines = []
        for i in idx:
            s = root / "samples" / f"{i:06d}"
            s.mkdir(parents=True)
            (s / "meta.json").write_text(json.dumps({"rig": {"width_px": 8, "height_px": 6}}))  # export checks it
            for v in (0, 1):
                write_png_u8(s / f"im{v}.png", rng.integers(0, 256, (6, 8, 3), dtype=np.uint8))
                write_png_u8(s / f"ppn{v}.png", rng.integers(0, 256, (6, 8, 3), dtype=np.uint8))
                d = np.full((6, 8), 10.0 + i + v, np.float32)
                d[0, 0] = np.inf
                write_pfm(s / f"disp{v}.pfm", d)
            lines.append(f"samples/{i:06d}/im0.png samples/{i:06d}/im1.png samples/{i:06d}/disp0.pfm\n")
        (root / "splits" / f"{split}.txt").write_text("".join(lines))
    return root


def sceneflow_things(root: Path, dstype: str, split: str) -> list[tuple[str, str, str]]:
    """FlyingThings3D pairs as their loaders find them: left images by the glob
    ``root/dstype/split/*/*/left/*.png`` (sorted); the right image by replacing ``left`` with
    ``right``; the disparity by replacing ``dstype`` with ``disparity`` and ``.png`` with ``.pfm``."""
    lefts = sorted(glob(os.path.join(str(root), dstype, split, "*/*/left/*.png")))
    return [(p, p.replace("left", "right"), p.replace(dstype, "disparity").replace(".png", ".pfm")) for p in lefts]


@pytest.mark.parametrize("copy", [False, True])
@pytest.mark.parametrize("image", ["rgb", "ppn"])
def test_export_is_found_by_the_sceneflow_glob(fake_dataset, tmp_path, copy, image):
    out = tmp_path / "sf"
    argv = ["export", str(fake_dataset), "--layout", "sceneflow", "--out", str(out), "--image", image]
    assert main(argv + (["--copy"] if copy else [])) == 0
    ft = out / "FlyingThings3D"  # IGEV's root; RAFT-Stereo joins 'FlyingThings3D' to its root itself
    for dstype in ("frames_finalpass", "frames_cleanpass"):
        train = sceneflow_things(ft, dstype, "TRAIN")
        test = sceneflow_things(ft, dstype, "TEST")
        assert len(train) == 3 and len(test) == 2  # TEST = val + test
        for left, right, disp in train + test:
            sample = fake_dataset / "samples" / Path(left).parents[1].name
            assert Path(left).read_bytes() == (sample / f"{'im' if image == 'rgb' else 'ppn'}0.png").read_bytes()
            assert Path(right).read_bytes() == (sample / f"{'im' if image == 'rgb' else 'ppn'}1.png").read_bytes()
            assert np.array_equal(read_pfm(disp), read_pfm(sample / "disp0.pfm"))
            for path in (left, right, disp):  # --copy: files of their own (same bytes, checked above)
                assert Path(path).is_symlink() is not copy, path
                if not copy:  # relative links: the tree can be moved with its dataset
                    assert not os.path.isabs(os.readlink(path))
            if not copy:
                assert Path(disp).resolve() == (sample / "disp0.pfm").resolve()
            else:
                assert Path(disp).read_bytes() == (sample / "disp0.pfm").read_bytes()
    # the monkaa / driving globs of IGEV (same root) must not pick anything up twice
    assert glob(os.path.join(str(ft), "frames_finalpass", "TRAIN", "*/left/*.png")) == []
    assert glob(os.path.join(str(ft), "frames_finalpass", "TRAIN", "*/*/*/left/*.png")) == []
    rec = json.loads((out / "export.json").read_text())
    assert rec["counts"] == {"TRAIN": 3, "TEST": 2} and rec["image"] == image
