"""Round trips and trainer conventions for synth.io (PFM, EXR, PNG, Middlebury calib.txt)."""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np
import pytest
from PIL import Image

from synth.errors import ConfigError
from synth.io import (
    read_calib,
    read_exr,
    read_pfm,
    read_png,
    write_calib,
    write_exr,
    write_mask_png,
    write_pfm,
    write_png_u8,
    write_png_u16,
)


def _disparity(h: int = 5, w: int = 7, seed: int = 0) -> np.ndarray:
    """Positive disparities with a distinctive value per row and a few +inf holes."""
    rng = np.random.default_rng(seed)
    d = (rng.random((h, w)) * 100 + np.arange(h)[:, None] * 1000).astype(np.float32)
    d[0, 0] = np.inf
    d[h - 1, w - 2] = np.inf
    return d


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# --------------------------------------------------------------------------------------------
# PFM
# --------------------------------------------------------------------------------------------


def _read_pfm_like_raft_stereo(path: Path) -> np.ndarray:
    """Independent reader following RAFT-Stereo / IGEV ``frame_utils.readPFM`` conventions.

    Their reader: first line stripped must be exactly b'PF' (colour) or b'Pf' (grey); the second
    line must match ``^(\\d+)\\s(\\d+)\\s$`` (so "W H\\n" and nothing else); the third line is a
    float whose sign picks the byte order (negative -> '<', else '>'); the rest of the file is
    read as float32 of that order, reshaped to (H, W[, 3]) and flipped upside down.
    """
    with open(path, "rb") as f:
        ident = f.readline().rstrip()
        assert ident in (b"Pf", b"PF"), ident
        m = re.match(rb"^(\d+)\s(\d+)\s$", f.readline())
        assert m is not None, "their dimension regex would reject this header"
        w, h = int(m.group(1)), int(m.group(2))
        scale = float(f.readline().rstrip())
        order = "<" if scale < 0 else ">"
        samples = np.fromfile(f, dtype=order + "f4")
    shape = (h, w, 3) if ident == b"PF" else (h, w)
    return np.flipud(samples.reshape(shape))


def test_pfm_round_trip_keeps_inf(tmp_path: Path) -> None:
    d = _disparity()
    p = tmp_path / "disp0.pfm"
    write_pfm(p, d)
    back = read_pfm(p)
    assert back.dtype == np.float32 and back.shape == d.shape
    np.testing.assert_array_equal(back, d)
    assert np.isposinf(back[0, 0]) and np.isposinf(back[-1, -2])
    assert back.flags.c_contiguous and back.flags.writeable


def test_pfm_matches_raft_stereo_reader(tmp_path: Path) -> None:
    d = _disparity(6, 9, seed=1)
    p = tmp_path / "disp0.pfm"
    write_pfm(p, d)
    theirs = _read_pfm_like_raft_stereo(p).astype(np.float32)
    np.testing.assert_array_equal(theirs, d)


def test_pfm_matches_opencv(tmp_path: Path) -> None:
    # cv2.imread(IMREAD_UNCHANGED) returns PFM top-to-bottom, float32, native order;
    # for 'PF' it returns the channels reversed (B, G, R), as for every other format.
    d = _disparity(4, 6, seed=2)
    p = tmp_path / "disp0.pfm"
    write_pfm(p, d)
    cv = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert cv is not None and cv.dtype == np.float32 and cv.shape == d.shape
    np.testing.assert_array_equal(cv, d)

    rgb = np.random.default_rng(3).random((4, 6, 3)).astype(np.float32)
    p3 = tmp_path / "rgb.pfm"
    write_pfm(p3, rgb)
    cv3 = cv2.imread(str(p3), cv2.IMREAD_UNCHANGED)
    assert cv3.dtype == np.float32 and cv3.shape == rgb.shape
    np.testing.assert_array_equal(cv3[..., ::-1], rgb)


def test_pfm_header_bytes_and_row_order(tmp_path: Path) -> None:
    h, w = 3, 4
    d = np.arange(h * w, dtype=np.float32).reshape(h, w)
    p = tmp_path / "d.pfm"
    write_pfm(p, d)
    raw = p.read_bytes()
    header = b"Pf\n4 3\n-1.0\n"
    assert raw.startswith(header)
    body = raw[len(header):]
    assert len(body) == h * w * 4
    rows = np.frombuffer(body, dtype="<f4").reshape(h, w)
    # The first row stored is the bottom image row.
    np.testing.assert_array_equal(rows[0], d[-1])
    np.testing.assert_array_equal(rows[-1], d[0])


def test_pfm_scale_is_written_negative(tmp_path: Path) -> None:
    p = tmp_path / "d.pfm"
    write_pfm(p, np.ones((2, 2), np.float32), scale=0.5)
    assert p.read_bytes().split(b"\n")[2] == b"-0.5"
    with pytest.raises(ValueError, match="scale"):
        write_pfm(p, np.ones((2, 2), np.float32), scale=-1.0)


def test_pfm_bytes_deterministic(tmp_path: Path) -> None:
    d = _disparity()
    write_pfm(tmp_path / "a.pfm", d)
    write_pfm(tmp_path / "b.pfm", d.astype(np.float64))  # cast to float32 on write
    assert _sha(tmp_path / "a.pfm") == _sha(tmp_path / "b.pfm")


def test_pfm_three_channel_round_trip(tmp_path: Path) -> None:
    rgb = np.random.default_rng(4).normal(size=(5, 3, 3)).astype(np.float32)
    rgb[1, 2, 0] = np.inf
    p = tmp_path / "c.pfm"
    write_pfm(p, rgb)
    assert p.read_bytes().startswith(b"PF\n3 5\n-1.0\n")
    np.testing.assert_array_equal(read_pfm(p), rgb)
    np.testing.assert_array_equal(_read_pfm_like_raft_stereo(p), rgb)


def test_pfm_reads_big_endian_and_loose_whitespace(tmp_path: Path) -> None:
    d = _disparity(3, 2, seed=5)
    p = tmp_path / "be.pfm"
    p.write_bytes(b"Pf 2 3\n1\n" + np.ascontiguousarray(d[::-1]).astype(">f4").tobytes())
    back = read_pfm(p)
    assert back.dtype == np.dtype(np.float32) and back.dtype.isnative
    np.testing.assert_array_equal(back, d)


def test_pfm_nan_refused_with_count(tmp_path: Path) -> None:
    d = _disparity()
    d[1, 1] = d[2, 3] = d[3, 3] = np.nan
    p = tmp_path / "d.pfm"
    with pytest.raises(ValueError, match=r"3 NaN"):
        write_pfm(p, d)
    assert not p.exists()


@pytest.mark.parametrize(
    ("array", "exc", "pattern"),
    [
        (np.ones((2, 2), np.int32), TypeError, "int32"),
        (np.ones((2, 2, 2), np.float32), ValueError, r"\[2, 2, 2\]"),
        (np.ones((4,), np.float32), ValueError, "shape"),
    ],
)
def test_pfm_bad_input_refused(tmp_path: Path, array: np.ndarray, exc: type, pattern: str) -> None:
    with pytest.raises(exc, match=pattern):
        write_pfm(tmp_path / "d.pfm", array)


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        (b"P6\n2 2\n255\n", "not a PFM"),
        (b"Pf\n2 x\n-1\n", "height"),
        (b"Pf\n2 2\nabc\n", "scale"),
        (b"Pf\n2 2\n0\n" + bytes(16), "non-zero"),
        (b"Pf\n2 2\n-1\n" + bytes(12), "12 bytes, expected 16"),
        (b"Pf\n2", "missing height"),
    ],
)
def test_pfm_malformed_files_name_the_file(tmp_path: Path, content: bytes, pattern: str) -> None:
    p = tmp_path / "broken.pfm"
    p.write_bytes(content)
    with pytest.raises(ValueError, match=pattern) as info:
        read_pfm(p)
    assert "broken.pfm" in str(info.value)


def test_inf_holes_are_invalid_under_trainer_valid_rules(tmp_path: Path) -> None:
    # RAFT-Stereo / IGEV dense datasets: valid = |disp| < 512 (StereoDataset.__getitem__);
    # Middlebury 2014 disp0.pfm: valid = disp < 1e3 (readDispMiddlebury). A 0 would be valid.
    d = _disparity()
    p = tmp_path / "disp0.pfm"
    write_pfm(p, d)
    theirs = _read_pfm_like_raft_stereo(p).astype(np.float32)
    has_gt = np.isfinite(d)
    np.testing.assert_array_equal(np.abs(theirs) < 512, has_gt & (np.abs(d) < 512))
    np.testing.assert_array_equal(theirs < 1e3, has_gt & (d < 1e3))
    assert not (np.abs(theirs) < 512)[0, 0]


# --------------------------------------------------------------------------------------------
# EXR
# --------------------------------------------------------------------------------------------


def _exr_channels() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(10)
    depth = rng.random((6, 8), dtype=np.float32) * 3
    depth[2, 3] = np.inf
    return {
        "RGB": rng.random((6, 8, 3), dtype=np.float32),
        "normal": rng.normal(size=(6, 8, 3)).astype(np.float32),
        "depth_m": depth,
        "ids": rng.integers(0, 2**32 - 1, size=(6, 8), dtype=np.uint32),
    }


def test_exr_multichannel_round_trip_exact(tmp_path: Path) -> None:
    ch = _exr_channels()
    p = tmp_path / "passes.exr"
    write_exr(p, ch)
    back = read_exr(p)
    assert sorted(back) == sorted(ch)
    for k, v in ch.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape, k
        np.testing.assert_array_equal(back[k], v, err_msg=k)


def test_exr_channel_names_in_file(tmp_path: Path) -> None:
    import OpenEXR

    p = tmp_path / "passes.exr"
    write_exr(p, _exr_channels(), compression="piz")
    names = set(OpenEXR.File(str(p), separate_channels=True).channels())
    assert names == {"R", "G", "B", "normal.R", "normal.G", "normal.B", "depth_m", "ids"}


def test_exr_rgba_and_non_contiguous_input(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    big = rng.random((6, 8, 5), dtype=np.float32)
    ch = {"RGBA": big[..., :4], "alpha": big[..., 4], "flow": big[::-1, :, :3]}
    p = tmp_path / "x.exr"
    write_exr(p, ch)
    back = read_exr(p)
    assert sorted(back) == ["RGBA", "alpha", "flow"]
    for k, v in ch.items():
        np.testing.assert_array_equal(back[k], v, err_msg=k)


def test_exr_deterministic_bytes(tmp_path: Path) -> None:
    ch = _exr_channels()
    write_exr(tmp_path / "a.exr", ch)
    write_exr(tmp_path / "b.exr", {k: ch[k].copy() for k in reversed(list(ch))})
    assert _sha(tmp_path / "a.exr") == _sha(tmp_path / "b.exr")


def test_exr_half_within_half_precision(tmp_path: Path) -> None:
    ch = _exr_channels()
    del ch["ids"]
    p = tmp_path / "h.exr"
    write_exr(p, ch, half=True)
    back = read_exr(p)
    for k, v in ch.items():
        assert back[k].dtype == np.float16, k
        finite = np.isfinite(v)
        np.testing.assert_array_equal(np.isposinf(back[k]), np.isposinf(v))
        # float16 has an 11-bit significand: relative error <= 2**-11 after rounding.
        np.testing.assert_allclose(
            back[k][finite].astype(np.float32), v[finite], rtol=2**-11, atol=2**-24
        )
    write_exr(tmp_path / "f.exr", ch)
    assert (tmp_path / "h.exr").stat().st_size < (tmp_path / "f.exr").stat().st_size


@pytest.mark.parametrize("compression", ["none", "rle", "zips", "zip", "piz"])
def test_exr_every_compression_is_lossless(tmp_path: Path, compression: str) -> None:
    ch = _exr_channels()
    p = tmp_path / f"{compression}.exr"
    write_exr(p, ch, compression=compression)  # type: ignore[arg-type]
    back = read_exr(p)
    for k, v in ch.items():
        np.testing.assert_array_equal(back[k], v, err_msg=k)


def test_exr_errors(tmp_path: Path) -> None:
    p = tmp_path / "e.exr"
    with pytest.raises(TypeError, match="int32"):
        write_exr(p, {"x": np.ones((2, 2), np.int32)})
    with pytest.raises(ValueError, match="3x2"):
        write_exr(p, {"a": np.ones((2, 2), np.float32), "b": np.ones((3, 2), np.float32)})
    with pytest.raises(ValueError, match="given twice"):
        write_exr(p, {"RGB": np.ones((2, 2, 3), np.float32), "R": np.ones((2, 2), np.float32)})
    with pytest.raises(ValueError, match=r"\[2, 2, 2\]"):
        write_exr(p, {"uv": np.ones((2, 2, 2), np.float32)})
    with pytest.raises(ConfigError, match="did you mean 'zip'"):
        write_exr(p, {"x": np.ones((2, 2))}, compression="zipp")  # type: ignore[arg-type]
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr")
    with pytest.raises(ValueError, match="bad.exr"):
        read_exr(bad)


# --------------------------------------------------------------------------------------------
# PNG
# --------------------------------------------------------------------------------------------


def _rgb_u8(h: int = 5, w: int = 7) -> np.ndarray:
    return np.random.default_rng(20).integers(0, 256, size=(h, w, 3), dtype=np.uint8)


def test_png_u8_round_trip_and_channel_order(tmp_path: Path) -> None:
    rgb = _rgb_u8()
    rgb[0, 0] = (255, 0, 0)  # pure red
    p = tmp_path / "im0.png"
    write_png_u8(p, rgb)
    back = read_png(p)
    assert back.dtype == np.uint8
    np.testing.assert_array_equal(back, rgb)
    bgr = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(bgr, rgb[..., ::-1])
    assert tuple(bgr[0, 0]) == (0, 0, 255)


def test_png_u8_reads_back_through_trainer_read_gen(tmp_path: Path) -> None:
    # RAFT-Stereo / IGEV: read_gen -> PIL.Image.open; then np.array(img).astype(np.uint8)[..., :3].
    rgb = _rgb_u8()
    p = tmp_path / "im0.png"
    write_png_u8(p, rgb)
    with Image.open(p) as img:
        assert img.mode == "RGB"
        theirs = np.array(img).astype(np.uint8)[..., :3]
    np.testing.assert_array_equal(theirs, rgb)


def test_png_u16_would_wrap_in_trainer_read_gen(tmp_path: Path) -> None:
    # Why stereo views must be 8-bit: a 16-bit grey PNG wraps modulo 256 in their cast.
    g = np.array([[0, 255, 256, 1000, 65535]], np.uint16)
    p = tmp_path / "g16.png"
    write_png_u16(p, g)
    with Image.open(p) as img:
        theirs = np.array(img).astype(np.uint8)
    np.testing.assert_array_equal(theirs, (g % 256).astype(np.uint8))


def test_png_u16_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(21)
    grey = rng.integers(0, 2**16, size=(4, 6), dtype=np.uint16)
    rgb = rng.integers(0, 2**16, size=(4, 6, 3), dtype=np.uint16)
    write_png_u16(tmp_path / "g.png", grey)
    write_png_u16(tmp_path / "c.png", rgb)
    g_back, c_back = read_png(tmp_path / "g.png"), read_png(tmp_path / "c.png")
    assert g_back.dtype == np.uint16 and c_back.dtype == np.uint16
    np.testing.assert_array_equal(g_back, grey)
    np.testing.assert_array_equal(c_back, rgb)
    bgr = cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(bgr, rgb[..., ::-1])


def test_mask_png_values(tmp_path: Path) -> None:
    mask = np.random.default_rng(22).random((5, 7)) > 0.5
    p = tmp_path / "mask0nocc.png"
    write_mask_png(p, mask)
    raw = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and raw.ndim == 2
    assert set(np.unique(raw).tolist()) <= {0, 255}
    np.testing.assert_array_equal(raw == 255, mask)
    # readDispMiddlebury: imageio.imread(mask0nocc.png) == 255
    np.testing.assert_array_equal(imageio.imread(p) == 255, mask)
    np.testing.assert_array_equal(read_png(p), np.where(mask, 255, 0).astype(np.uint8))


def test_png_bytes_deterministic(tmp_path: Path) -> None:
    rgb = _rgb_u8(16, 16)
    write_png_u8(tmp_path / "a.png", rgb)
    write_png_u8(tmp_path / "b.png", rgb.copy())
    assert _sha(tmp_path / "a.png") == _sha(tmp_path / "b.png")


@pytest.mark.parametrize(
    ("func", "array", "exc", "pattern"),
    [
        (write_png_u8, np.zeros((4, 4, 3), np.float32), TypeError, "float32"),
        (write_png_u8, np.zeros((4, 4, 3), np.uint16), TypeError, "uint16"),
        (write_png_u8, np.zeros((4, 4), np.uint8), ValueError, r"\[4, 4\]"),
        (write_png_u8, np.zeros((4, 4, 4), np.uint8), ValueError, r"\[4, 4, 4\]"),
        (write_png_u16, np.zeros((4, 4), np.uint8), TypeError, "uint8"),
        (write_png_u16, np.zeros((4, 4, 2), np.uint16), ValueError, r"\[4, 4, 2\]"),
        (write_mask_png, np.zeros((4, 4), np.uint8), TypeError, "uint8"),
        (write_mask_png, np.zeros((4, 4, 1), bool), ValueError, "shape"),
    ],
)
def test_png_bad_input_refused(
    tmp_path: Path,
    func: Callable[[Path, np.ndarray], None],
    array: np.ndarray,
    exc: type[Exception],
    pattern: str,
) -> None:
    p = tmp_path / "x.png"
    with pytest.raises(exc, match=pattern):
        func(p, array)
    assert not p.exists()


def test_read_png_rejects_non_png(tmp_path: Path) -> None:
    p = tmp_path / "fake.png"
    p.write_bytes(b"Pf\n1 1\n-1\n\x00\x00\x00\x00")
    with pytest.raises(ValueError, match="fake.png"):
        read_png(p)


# --------------------------------------------------------------------------------------------
# Middlebury calib.txt
# --------------------------------------------------------------------------------------------

_NUM = r"-?\d+(?:\.\d+)?"
_DEC = r"-?\d+\.\d+"  # matrix entries, doffs, baseline: always with a decimal point
_CALIB_LINES = [
    rf"cam0=\[({_DEC}) 0 ({_DEC}); 0 ({_DEC}) ({_DEC}); 0 0 1\]",
    rf"cam1=\[({_DEC}) 0 ({_DEC}); 0 ({_DEC}) ({_DEC}); 0 0 1\]",
    rf"doffs=({_DEC})",
    rf"baseline=({_DEC})",
    r"width=(\d+)",
    r"height=(\d+)",
    r"ndisp=(\d+)",
    r"isint=0",
    rf"vmin=({_NUM})",
    rf"vmax=({_NUM})",
    rf"dyavg=({_NUM})",
    rf"dymax=({_NUM})",
]


def _K(f: float, cx: float, cy: float) -> np.ndarray:
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def test_calib_round_trip(tmp_path: Path) -> None:
    K0 = _K(1234.5678901234, 319.123456789, 239.987654321)
    K1 = _K(1234.5678901234, 331.5, 239.987654321)
    p = tmp_path / "calib.txt"
    write_calib(
        p, K0, K1, baseline_mm=50.123456789012, width=640, height=480, ndisp=192,
        vmin=3.25, vmax=150,
    )
    c = read_calib(p)
    np.testing.assert_array_equal(c["K0"], K0)
    np.testing.assert_array_equal(c["K1"], K1)
    assert c["K0"].dtype == np.float64 and c["K0"].shape == (3, 3)
    assert c["doffs"] == K1[0, 2] - K0[0, 2]
    assert c["baseline"] == 50.123456789012
    assert (c["width"], c["height"], c["ndisp"], c["isint"]) == (640, 480, 192, 0)
    assert all(isinstance(c[k], int) for k in ("width", "height", "ndisp", "isint"))
    assert (c["vmin"], c["vmax"], c["dyavg"], c["dymax"]) == (3.25, 150.0, 0.0, 0.0)


def test_calib_text_matches_middlebury_2014_layout(tmp_path: Path) -> None:
    K0 = _K(3997.684, 1176.728, 1011.728)
    K1 = _K(3997.684, 1307.839, 1011.728)
    p = tmp_path / "calib.txt"
    write_calib(p, K0, K1, 193.001, 2964, 1988, 280, 31, 257, doffs=131.111)
    text = p.read_text(encoding="ascii")
    assert text.endswith("\n") and "\r" not in text
    lines = text.splitlines()
    assert len(lines) == len(_CALIB_LINES)
    for line, pattern in zip(lines, _CALIB_LINES):
        assert re.fullmatch(pattern, line), (line, pattern)
    assert lines[0] == "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]"
    assert lines[2:] == [
        "doffs=131.111", "baseline=193.001", "width=2964", "height=1988", "ndisp=280",
        "isint=0", "vmin=31", "vmax=257", "dyavg=0", "dymax=0",
    ]
    # Integral focal lengths still carry a decimal point (parse's {:f} needs one).
    write_calib(p, _K(1000, 320, 240), _K(1000, 320, 240), 50, 640, 480, 64, 0, 60)
    first = p.read_text().splitlines()[0]
    assert first == "cam0=[1000.0 0 320.0; 0 1000.0 240.0; 0 0 1]"
    assert "doffs=0.0" in p.read_text().splitlines()


def test_calib_reads_real_middlebury_text(tmp_path: Path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text(
        "cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\r\n"
        "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\r\n"
        "doffs=131.111\r\nbaseline=193.001\r\nwidth=2964\r\nheight=1988\r\nndisp=280\r\n"
        "isint=0\r\nvmin=31\r\nvmax=257\r\ndyavg=0.918\r\ndymax=1.516\r\n",
        encoding="ascii",
        newline="",
    )
    c = read_calib(p)
    assert c["K1"][0, 2] == 1307.839 and c["doffs"] == 131.111 and c["dymax"] == 1.516


def test_calib_errors(tmp_path: Path) -> None:
    p = tmp_path / "calib.txt"
    K = _K(1000.0, 320.0, 240.0)
    skew = K.copy()
    skew[0, 1] = 0.5
    with pytest.raises(ValueError, match="K1.*no skew"):
        write_calib(p, K, skew, 50.0, 640, 480, 64, 0, 60)
    with pytest.raises(ValueError, match="baseline_mm"):
        write_calib(p, K, K, -50.0, 640, 480, 64, 0, 60)
    with pytest.raises(ValueError, match="width"):
        write_calib(p, K, K, 50.0, 640.5, 480, 64, 0, 60)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="vmin"):
        write_calib(p, K, K, 50.0, 640, 480, 64, 70, 60)
    p.write_text("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=abc\n")
    with pytest.raises(ValueError, match=r"calib.txt:2: baseline"):
        read_calib(p)
    p.write_text("cam0=[1 0 2; 0 1 3]\n")
    with pytest.raises(ValueError, match="3x3"):
        read_calib(p)
    p.write_text("cam0=[1 0 2; 0 1 3; 0 0 1]\nwidth=640\n")
    with pytest.raises(ValueError, match="missing calib key"):
        read_calib(p)


# --- the projector pass's per-primary split on disk (synth.io.passes) ---------------------------


def _factorised_primaries(rng, h=24, w=32):
    """``P_kc = E_k(x) · w_ck``: each primary's light, split into camera channels in the fixed
    shares of a surface whose reflectance is constant across each LED line."""
    shares = rng.dirichlet(np.ones(3), size=3)  # [k, c], rows sum to 1
    light = rng.uniform(0.0, 1.0, (3, h, w)) * rng.uniform(0.5, 2.0, 3)[:, None, None]
    return light[..., None] * shares[:, None, None, :], shares


@pytest.mark.parametrize("encoding", ["float32", "half"])
@pytest.mark.parametrize("split", ["channels", "shares"])
def test_pass_file_round_trip_equals_what_generate_develops_from(tmp_path, encoding, split):
    from synth.io.passes import read_pass, stored_passes, write_pass

    rng = np.random.default_rng(3)
    prim, shares = _factorised_primaries(rng)
    prim = (prim * 3e15).astype(np.float32)
    total = prim.astype(np.float64).sum(axis=0).astype(np.float32)
    write_pass(tmp_path / "p.exr", total, prim, encoding, split, shares)
    back = read_pass(tmp_path / "p.exr")
    ref = stored_passes(total, prim, encoding, split, shares)
    assert np.array_equal(back.total, ref.total) and np.array_equal(back.primaries, ref.primaries)
    # the split always sums to the stored pass (float32 rounding of the sum only)
    np.testing.assert_allclose(back.primaries.astype(np.float64).sum(axis=0), back.total, rtol=2e-6, atol=0)
    # ... and reconstructs the primaries to the encoding's precision when the reflectance is
    # constant across each LED line (exact for 'channels' whatever the surface)
    tol = 1e-6 if encoding == "float32" else 2e-3
    np.testing.assert_allclose(back.primaries, prim, rtol=tol, atol=tol * float(prim.max()))


def test_shares_split_error_on_a_coloured_surface_is_second_order_in_the_dlp_gains():
    """Where a surface's reflectance varies across an LED line the 'shares' split is not exact,
    but a DLP gain vector g changes the image by Σ_k (g_k − 1) P_kc, so the image error is the
    split's error times (g − 1): zero at g = 1, linear in the imbalance."""
    from synth.io.passes import stored_passes

    rng = np.random.default_rng(4)
    prim, shares = _factorised_primaries(rng)
    prim = prim * rng.uniform(0.8, 1.25, prim.shape)  # channel shares that vary per pixel
    total = prim.sum(axis=0)
    rec = stored_passes(total.astype(np.float32), prim.astype(np.float32), "float32", "shares", shares).primaries
    errs = []
    for eps in (0.0, 0.05, 0.1):
        g = np.array([1.0 + eps, 1.0 - eps, 1.0])[:, None, None, None]
        img, img_rec = (g * prim).sum(axis=0), (g * rec).sum(axis=0)
        errs.append(float(np.max(np.abs(img_rec - img) / img.max())))
    assert errs[0] < 1e-6
    assert errs[2] == pytest.approx(2 * errs[1], rel=0.02)
    assert 0 < errs[1] < 0.05 * 0.25  # (g - 1) times the split's error (the per-pixel share spread, ±25 %)


def test_a_pass_file_without_its_split_layers_is_refused(tmp_path):
    import OpenEXR

    from synth.io.passes import read_pass

    rgb = np.ones((4, 5), np.float32)
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, "synth_pass_encoding": "float32",
           "synth_primary_split": "shares"}
    OpenEXR.File(hdr, {"R": rgb, "G": rgb, "B": rgb, "share_r": rgb}).write(str(tmp_path / "p.exr"))
    with pytest.raises(ValueError, match=r"lacks its layers \['share_g'\]"):
        read_pass(tmp_path / "p.exr")


@pytest.mark.parametrize("encoding", ["half", "float32"])
def test_a_plain_openexr_reader_gets_the_physical_values_in_the_named_unit(tmp_path, encoding):
    """Read with OpenEXR alone (no synth code): the header names the unit, and the channel values
    times that unit are the photon radiance written, to the encoding's precision (half: 2^-11
    relative; float32: one rounding), for every layer (the RGB pass and the primaries' shares).
    Two passes of very different levels (an ambient and a projector pass) share the unit."""
    import OpenEXR

    from synth.io.passes import write_pass

    rng = np.random.default_rng(2)
    levels = {"proj": 3e17, "amb": 2e15}  # photons s^-1 m^-2 sr^-1
    for name, level in levels.items():
        total = (level * rng.uniform(0.1, 1.0, (6, 7, 3))).astype(np.float32)
        prim = (total[None] * np.array([0.3, 0.5, 0.2])[:, None, None, None]).astype(np.float32)
        shares = np.full((3, 3), 1 / 3)
        write_pass(tmp_path / f"{name}.exr", total, prim if name == "proj" else None, encoding, "shares", shares)
        f = OpenEXR.File(str(tmp_path / f"{name}.exr"))
        header = f.header()
        assert header["units"].startswith("1e16 photons s^-1 m^-2 sr^-1")
        unit = float(header["units"].split()[0])
        assert unit == 1e16
        assert not any(k.startswith("synth_scale") for k in header)  # no hidden scale
        ch = f.channels()
        rgb = ch["RGB"].pixels  # OpenEXR's own grouping of the R, G, B channels
        tol = 2.0**-11 if encoding == "half" else 1e-7
        np.testing.assert_allclose(rgb.astype(np.float64) * unit, total, rtol=tol)
        if name == "proj":
            np.testing.assert_allclose(ch["share_r"].pixels.astype(np.float64) * unit, prim[0].sum(-1), rtol=tol)


def test_noise_matched_passes_round_within_the_camera_noise_and_shrink(tmp_path):
    """half_noise_matched: over six decades of signal, the RMS rounding error of the stored values is
    at most the configured fraction of the camera's temporal noise √(e + σ_d²) (e the mean electrons
    of the value at the noise model's exposure), each value is still a physical value in the pass
    unit (it differs from plain half only by a rounding), and the files are smaller than plain
    half. Measured on this field: RMS 0.061 of the noise for 0.1 asked, 29 % fewer bytes."""
    from synth.io.passes import PASS_UNIT_PHOTONS, PassNoise, read_pass, stored_passes, write_pass

    rng = np.random.default_rng(8)
    k = 1.47e-12 * 0.05  # electrons per photon s^-1 m^-2 sr^-1: a native 5.86 µm pixel at f/4, 50 ms
    noise = PassNoise(k * PASS_UNIT_PHOTONS, 7.2, 0.1)
    # a smooth field over 6 decades of electrons (1e-2 .. 1e4 e-) with 1 % texture, [H, W, 3]
    e = 10.0 ** rng.uniform(-2, 4.5, (200, 300, 1)) * (1 + 0.01 * rng.standard_normal((200, 300, 3)))
    total = (e / k).astype(np.float32)
    got = stored_passes(total, None, "half_noise_matched", noise=noise).total.astype(np.float64) * k
    plain = stored_passes(total, None, "half").total.astype(np.float64) * k
    ratio = (got - plain) / np.sqrt(plain + 7.2**2)
    rms = float(np.sqrt(np.mean(ratio**2)))
    assert 0.02 < rms <= 0.1, rms
    for lo, hi in ((1e-2, 1), (1, 100), (100, 1e4), (1e4, 4e4)):  # within the budget at every level
        band = (plain >= lo) & (plain < hi)
        assert np.sqrt(np.mean(ratio[band] ** 2)) <= 0.1
    write_pass(tmp_path / "m.exr", total, None, "half_noise_matched", noise=noise)
    write_pass(tmp_path / "h.exr", total, None, "half")
    np.testing.assert_array_equal(read_pass(tmp_path / "m.exr").total, stored_passes(total, None, "half_noise_matched",
                                                                                    noise=noise).total)
    assert (tmp_path / "m.exr").stat().st_size < 0.9 * (tmp_path / "h.exr").stat().st_size
    with pytest.raises(ValueError, match="needs the camera's noise"):
        stored_passes(total, None, "half_noise_matched")


def test_noise_rounding_table_equals_the_rounding_of_each_value():
    """round_to_noise looks each float16 bit pattern up in a table built once per noise: the same
    as rounding every value by itself, for signed values over the whole float16 range."""
    from synth.io.passes import PassNoise, _round_to_noise_values, round_to_noise

    rng = np.random.default_rng(3)
    h = (rng.choice([-1.0, 1.0], (64, 96, 3)) * 10.0 ** rng.uniform(-7, 4.8, (64, 96, 3))).astype(np.float16)
    for noise in (PassNoise(100.0, 7.2), PassNoise(0.37, 2.1, 0.05)):
        got = round_to_noise(h, noise)
        np.testing.assert_array_equal(got.view(np.uint16), _round_to_noise_values(h, noise).view(np.uint16))
        assert got.shape == h.shape and got.dtype == np.float16
