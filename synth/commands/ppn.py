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
            "Decode the wrapped phase and modulation of an RGB phase speckle stereo pair "
            "(paper eq. 4) and write ppn0/ppn1 as 8-bit PNG (network input), float EXR "
            "(phase, modulation) and a JSON sidecar."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("left", metavar="LEFT", type=Path, help="left image (8/16-bit RGB)")
    p.add_argument("right", metavar="RIGHT", type=Path, help="right image (8/16-bit RGB)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder")
    p.add_argument(
        "--decoder",
        default=d.decoder,
        help=f"phase decoder, one of {sorted(PHASE_DECODERS)}",
    )
    p.add_argument(
        "--encoding", default=d.encoding, help=f"8-bit encoding, one of {sorted(ENCODINGS)}"
    )
    p.add_argument(
        "--min-modulation",
        metavar="X",
        type=float,
        default=d.min_modulation,
        help="mask pixels whose modulation is below X (linear units, 1.0 = full scale)",
    )
    p.add_argument(
        "--relative",
        action="store_true",
        help="read --min-modulation as a fraction of each image's largest modulation",
    )
    p.add_argument(
        "--inverse-tone",
        choices=("srgb", "gamma", "linear"),
        default="srgb",
        help="tone curve of the input images to undo before decoding ('linear': none)",
    )
    p.add_argument("--gamma", type=float, default=d.gamma, help="exponent for --inverse-tone gamma")
    p.add_argument(
        "--modulation-full-scale",
        metavar="M",
        type=float,
        default=d.modulation_full_scale,
        help="modulation mapped to 255 in the encoding",
    )
    return p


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
    try:
        from synth.io.exr import write_exr
    except ImportError:  # fall back on the OpenEXR package directly
        import OpenEXR

        header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
        channels = {
            "phase": np.ascontiguousarray(result.phase_rad, dtype=np.float32),
            "modulation": np.ascontiguousarray(result.modulation, dtype=np.float32),
        }
        OpenEXR.File(header, channels).write(os.fspath(path))
        return
    write_exr(path, {"phase": result.phase_rad, "modulation": result.modulation})


def _write_png(path: Path, rgb_u8: np.ndarray) -> None:
    from synth.io import write_png_u8

    write_png_u8(path, rgb_u8)


def run(args: argparse.Namespace) -> int:
    """Run ``synth ppn``; 0 on success, 2 on bad arguments or unreadable input."""
    from synth.config_base import validation_error_to_config_error
    from synth.io.atomic import atomic_output_dir

    try:
        cfg = PpnConfig(
            decoder=args.decoder,
            encoding=args.encoding,
            min_modulation=args.min_modulation,
            modulation_threshold="relative" if args.relative else "absolute",
            inverse_tone=args.inverse_tone,
            gamma=args.gamma,
            modulation_full_scale=args.modulation_full_scale,
        )
    except ValidationError as err:
        raise validation_error_to_config_error(err, PpnConfig, "ppn") from None
    images = [_read_rgb(Path(args.left)), _read_rgb(Path(args.right))]
    if images[0].shape != images[1].shape:
        raise ConfigError(f"LEFT and RIGHT differ in size: {images[0].shape} vs {images[1].shape}")
    sidecar: dict[str, Any] = {
        "config": cfg.model_dump(mode="json"),
        "decoder": cfg.decoder,
        "encoding": cfg.encoding,
        "inputs": [os.fspath(args.left), os.fspath(args.right)],
        "views": [],
    }
    with atomic_output_dir(Path(args.out), "--out", merge=True) as out:
        for i, img in enumerate(images):
            res = ppn(img, cfg)
            _write_png(out / f"ppn{i}.png", ppn_to_u8(res, cfg.encoding, cfg.modulation_full_scale))
            _write_exr(out / f"ppn{i}.exr", res)
            sidecar["views"].append({"index": i, "dtype": str(img.dtype), **res.info()})
        (out / "ppn.json").write_text(json.dumps(sidecar, indent=2) + "\n", encoding="utf-8")
    print(f"wrote ppn0/ppn1 (.png, .exr) and ppn.json to {args.out}")
    return 0
