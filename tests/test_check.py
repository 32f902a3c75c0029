"""``synth check``: a sound tiny dataset passes; each kind of corruption of a copy is reported."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from synth.cli import main
from synth.io import read_exr, read_pfm, read_png, write_exr, write_mask_png, write_pfm

pytestmark = pytest.mark.render

TINY = ["--set", "rig.resolution_scale=0.05", "--set", "render.projector_spp=4", "--set", "render.ambient_spp=4",
        "--set", "render.projector_max_depth=2", "--set", "seed=11"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("check") / "ds"
    assert main(["generate", *TINY, "--num", "2", "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    return out


def _s(ds: Path, i: int = 0) -> Path:
    return ds / "samples" / f"{i:06d}"


def _nan_depth(ds):
    z = read_exr(_s(ds) / "depth0.exr")["Z"].copy()
    z[3, 4] = np.nan
    write_exr(_s(ds) / "depth0.exr", {"Z": z})


def _inf_on_nocc(ds):
    d = read_pfm(_s(ds) / "disp0.pfm").copy()
    m = read_png(_s(ds) / "mask0nocc.png") == 255
    d[np.argwhere(m)[0][0], np.argwhere(m)[0][1]] = np.inf
    write_pfm(_s(ds) / "disp0.pfm", d)


def _nan_disp(ds):  # our writer refuses NaN: patch the last float32 of the file
    p = _s(ds, 1) / "disp1.pfm"
    p.write_bytes(p.read_bytes()[:-4] + np.array([np.nan], "<f4").tobytes())


def _wrong_disp(ds):
    d = read_pfm(_s(ds) / "disp0.pfm").copy()
    d[np.isfinite(d)] *= 1.01
    write_pfm(_s(ds) / "disp0.pfm", d)


def _truncate(ds):
    p = _s(ds, 1) / "disp1.pfm"
    p.write_bytes(p.read_bytes()[:100])


def _bad_gt_figure(ds):
    p = _s(ds) / "meta.json"
    meta = json.loads(p.read_text())
    meta["ground_truth"]["check"]["max_reprojection_error_px"] = 0.5
    p.write_text(json.dumps(meta))


def _grey_mask(ds):
    m = read_png(_s(ds) / "mask0lit.png")
    write_mask_png(_s(ds) / "mask0lit.png", m > 0)  # still binary: then poke a grey value in
    from PIL import Image

    a = np.asarray(Image.open(_s(ds) / "mask0lit.png")).copy()
    a[0, 0] = 128
    Image.fromarray(a).save(_s(ds) / "mask0lit.png")


CORRUPTIONS = {
    "missing file": (lambda ds: (_s(ds) / "im1.png").unlink(), "000000: missing files: im1.png"),
    "NaN in EXR": (_nan_depth, "000000: depth0.exr: 1 NaN values in channel Z"),
    "inf on non-occluded": (_inf_on_nocc, "000000: disp0.pfm: 1 non-occluded pixels (mask0nocc) without a finite disparity"),
    "NaN in PFM": (_nan_disp, "000001: disp1.pfm: 1 NaN values"),
    "disparity != fx*B/Z": (_wrong_disp, "000000: disp0.pfm: disparity != fx*B/Z"),
    "truncated PFM": (_truncate, "000001: disp1.pfm: unreadable"),
    "GT figure out of tolerance": (_bad_gt_figure, "000000: GT check figure 0.5 px is not within its tolerance"),
    "grey mask": (_grey_mask, "000000: mask0lit.png: values other than 0/255"),
    "incomplete folder": (lambda ds: (_s(ds, 1) / "meta.json").unlink(), "000001: incomplete sample folder"),
    "sample deleted": (lambda ds: shutil.rmtree(_s(ds, 1)), "dataset: manifest.json differs from the sample folders"),
    "recorded failure": (lambda ds: ((ds / "errors").mkdir(), (ds / "errors" / "000007.txt").write_text("x")),
                         "000007: failed during generation"),
    "truncated PNG": (lambda ds: (_s(ds) / "raw0.png").write_bytes((_s(ds) / "raw0.png").read_bytes()[:300]),
                      "000000: raw0.png: unreadable (InputFileError: "),
    "meta.json not UTF-8": (lambda ds: (_s(ds) / "meta.json").write_bytes(b"\xff\xfe{}"),
                            "000000: meta.json unreadable: "),
    "scene.yaml truncated": (lambda ds: (_s(ds) / "scene.yaml").write_text("shapes: [\n"), "000000: scene.yaml: unreadable"),
}


def test_sound_dataset_passes(dataset, capsys):
    assert main(["check", str(dataset)]) == 0
    assert "check: 2 samples" in capsys.readouterr().out


@pytest.mark.parametrize("kind", list(CORRUPTIONS))
def test_corruption_is_reported(kind, dataset, tmp_path, capsys):
    ds = tmp_path / "copy"
    shutil.copytree(dataset, ds)
    corrupt, needle = CORRUPTIONS[kind]
    corrupt(ds)
    capsys.readouterr()
    assert main(["check", str(ds)]) == 1
    cap = capsys.readouterr()
    assert needle in cap.out, cap.out
    assert "problem(s)" in cap.err


def test_leftover_tmp_is_only_a_note(dataset, tmp_path, capsys):
    ds = tmp_path / "copy"
    shutil.copytree(dataset, ds)
    (ds / "samples" / ".tmp-000005-123").mkdir()
    assert main(["check", str(ds)]) == 0
    assert "1 leftover .tmp-* folders" in capsys.readouterr().out


def test_not_a_dataset(tmp_path, capsys):
    assert main(["check", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("synth check: error:")
