"""``synth ppn``: phase pre-normalization (paper §3.2) of any stereo pair, e.g. real captures.

Example::

    synth ppn left.png right.png --out out/ppn
    synth ppn im0.png im1.png --out out/ppn --inverse-tone srgb --decoder paper \\
        --min-modulation 0.02

Writes into ``--out``: ``ppn0.png`` / ``ppn1.png`` (network-ready 8-bit encoding),
``ppn0.exr`` / ``ppn1.exr`` (float32 channels ``phase`` in rad and ``modulation`` in the linear
input's units, 0..1 of full scale) and ``ppn.json`` naming the decoder, encoding and thresholds.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import ValidationError

from synth.errors import ConfigError
from synth.camera.ppn import ENCODINGS, PHASE_DECODERS, PpnResult, ppn, ppn_to_u8
from synth.camera.config import PpnConfig


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register the ``ppn`` subcommand on an ``argparse`` subparsers object."""
    d = PpnConfig()
    p = subparsers.add_parser(
        "ppn",
        help="phase pre-normalization of a stereo pair (synthetic or real captures)",
        description=(
            f"Decode the wrapped phase and modulation of an RGB phase speckle stereo pair (decoder "
            f"{d.decoder!r} by default, the three-step arctangent; --decoder paper: the paper's eq. 4) and write "
            "ppn0/ppn1 as 8-bit PNG (network input), float EXR (phase, modulation) and a JSON sidecar. For the "
            "im0.png/im1.png of a synth sample (a meta.json beside them), every option left out is taken from "
            "that sample (its ISP tone curve, its PPN decoder, encoding and thresholds), so the output "
            "reproduces the sample's own ppn0/ppn1.png up to the 8-bit rounding of the images; for other "
            f"images the defaults are those of a linear camera (inverse tone {d.inverse_tone!r})."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("left", metavar="LEFT", type=Path, help="left image (8/16-bit RGB)")
    p.add_argument("right", metavar="RIGHT", type=Path, help="right image (8/16-bit RGB)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True,
                   help="output folder: new, empty, or an earlier `synth ppn` output (replaced whole)")
    p.add_argument("--decoder", default=None,
                   help=f"phase decoder, one of {sorted(PHASE_DECODERS)} (default: the sample's, else {d.decoder})")
    p.add_argument("--encoding", default=None,
                   help=f"8-bit encoding, one of {sorted(ENCODINGS)} (default: the sample's, else {d.encoding})")
    p.add_argument(
        "--min-modulation",
        metavar="X",
        type=float,
        default=None,
        help=f"mask pixels whose modulation is below X (linear units, 1.0 = full scale; default: the sample's, "
             f"else {d.min_modulation:g})",
    )
    p.add_argument(
        "--relative",
        action="store_true",
        help="read --min-modulation as a fraction of each image's largest modulation",
    )
    p.add_argument(
        "--inverse-tone",
        choices=("srgb", "gamma", "linear"),
        default=None,
        help=f"tone curve of the input images to undo before decoding ('linear': none; default: the sample's ISP "
             f"tone, else {d.inverse_tone})",
    )
    p.add_argument("--gamma", type=float, default=None,
                   help=f"exponent for --inverse-tone gamma (default: the sample's, else {d.gamma:g})")
    p.add_argument(
        "--modulation-full-scale",
        metavar="M",
        type=float,
        default=None,
        help=f"modulation mapped to 255 in the encoding (default: the sample's, else {d.modulation_full_scale:g})",
    )
    return p


def sample_settings(left: Path) -> tuple[dict[str, Any], Path | None]:
    """The PPN settings of the synth sample LEFT belongs to (its folder's meta.json: the left
    camera's PPN config, and the inverse of its ISP tone curve), or ({}, None) for any other
    image. The ISP maps linear x to ``tone(exposure_scale * x)``, so the modulation threshold and
    full scale are multiplied by ``exposure_scale`` to keep the sample's mask and encoding."""
    meta_path = left.parent / "meta.json"
    if left.name not in ("im0.png", "im1.png") or not meta_path.is_file():
        return {}, None
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        cam = meta["cameras"][0]
        ppn_cfg = dict(cam["ppn"]["config"])
        isp = cam["isp"]["config"]
        scale = float(isp.get("exposure_scale", 1.0))
        ppn_cfg.update(inverse_tone=isp["tone"], gamma=float(isp.get("gamma", 2.2)))
        ppn_cfg["min_modulation"] = float(ppn_cfg["min_modulation"]) * (
            scale if ppn_cfg.get("modulation_threshold") == "absolute" else 1.0)
        ppn_cfg["modulation_full_scale"] = float(ppn_cfg["modulation_full_scale"]) * scale
    except (OSError, ValueError, KeyError, TypeError, IndexError, AttributeError):
        return {}, None  # not a synth sample's meta.json: the plain defaults
    return ppn_cfg, meta_path


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    from synth.errors import InputFileError
    from synth.io.native_output import captured_native_output
    from synth.io.text import read_bytes_file

    data = np.frombuffer(read_bytes_file(path, "image file"), dtype=np.uint8)
    if data.size == 0:
        raise InputFileError(f"{path}: empty file, expected an image")
    with captured_native_output(pass_on=False) as native:
        img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        why = native.first_line()
        raise InputFileError(f"{path}: not an image OpenCV can decode (truncated or corrupt?)" + (f": {why}" if why else ""))
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise InputFileError(f"{path}: expected an RGB image, got shape {img.shape}")
    if img.dtype not in (np.uint8, np.uint16):
        raise InputFileError(f"{path}: expected 8- or 16-bit pixels, got {img.dtype}")
    return np.ascontiguousarray(img[..., 2::-1])  # BGR(A) -> RGB


def _write_exr(path: Path, result: PpnResult) -> None:
    from synth.io.exr import write_exr

    write_exr(path, {"phase": result.phase_rad, "modulation": result.modulation})


def _write_png(path: Path, rgb_u8: np.ndarray) -> None:
    from synth.io import write_png_u8

    write_png_u8(path, rgb_u8)


def run(args: argparse.Namespace) -> int:
    """Run ``synth ppn``; 0 on success, 2 on bad arguments or unreadable input."""
    from synth.config_base import validation_error_to_config_error
    from synth.io.atomic import atomic_output_dir
    from synth.io.outputs import check_output_place
    from synth.io.text import write_json

    given = {k: v for k, v in (("decoder", args.decoder), ("encoding", args.encoding),
                                ("min_modulation", args.min_modulation), ("inverse_tone", args.inverse_tone),
                                ("gamma", args.gamma), ("modulation_full_scale", args.modulation_full_scale)) if v is not None}
    if args.relative:
        given["modulation_threshold"] = "relative"
    base, meta_path = sample_settings(Path(args.left))
    try:
        cfg = PpnConfig(**{**base, **given})
    except ValidationError as err:
        raise validation_error_to_config_error(err, PpnConfig, "ppn") from None
    if meta_path is not None:
        taken = sorted(set(base) - set(given) - {"modulation_threshold"})
        print(f"settings from {meta_path}: " + ", ".join(f"{k}={getattr(cfg, k)!r}" for k in taken))
    images = [_read_rgb(Path(args.left)), _read_rgb(Path(args.right))]
    check_output_place(args.out, [("LEFT", args.left), ("RIGHT", args.right)])
    if images[0].shape != images[1].shape:
        raise ConfigError(f"LEFT and RIGHT differ in size: {images[0].shape} vs {images[1].shape}")
    sidecar: dict[str, Any] = {
        "config": cfg.model_dump(mode="json"),
        "decoder": cfg.decoder,
        "encoding": cfg.encoding,
        "inputs": [os.fspath(args.left), os.fspath(args.right)],
        "views": [],
    }
    with atomic_output_dir(Path(args.out), "--out", command="ppn") as out:  # replaces only an earlier ppn output
        for i, img in enumerate(images):
            res = ppn(img, cfg)
            _write_png(out / f"ppn{i}.png", ppn_to_u8(res, cfg.encoding, cfg.modulation_full_scale))
            _write_exr(out / f"ppn{i}.exr", res)
            sidecar["views"].append({"index": i, "dtype": str(img.dtype), **res.info()})
        write_json(out / "ppn.json", sidecar)
    print(f"wrote ppn0/ppn1 (.png, .exr) and ppn.json to {args.out}")
    return 0
