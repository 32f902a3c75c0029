"""The RGB phase speckle pattern (paper §3.1, eqs. 1-3) and its quality metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from synth.errors import ConfigError
from synth.rig.pattern import SCRAMBLE_METHODS, make_pattern, pattern_quality, phase_to_rgb, save_pattern
from synth.rig.config import PatternConfig

SMALL = dict(width_px=190, height_px=101, cell_px=3)  # not multiples of the cell: crop path


def _decode(rgb: np.ndarray) -> np.ndarray:
    """Standard three-step decode of (R, G, B) = a + b cos(φ + 2π/3, φ, φ − 2π/3)."""
    r, g, b = (rgb[..., i].astype(np.float64) for i in range(3))
    return np.arctan2(math.sqrt(3.0) * (b - r), 2.0 * g - r - b)


def _wrapped_diff(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.abs(np.angle(np.exp(1j * (np.asarray(x, np.float64) - np.asarray(y, np.float64)))))


# ---------------------------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------------------------


def test_phase_to_rgb_matches_equations_1_to_3():
    phi = np.linspace(-math.pi, math.pi, 97)
    a, b = 0.4, 0.3
    rgb = phase_to_rgb(phi, a, b)
    assert rgb.shape == (97, 3)
    np.testing.assert_allclose(rgb[:, 0], a + b * np.cos(phi + 2 * math.pi / 3), atol=1e-15)
    np.testing.assert_allclose(rgb[:, 1], a + b * np.cos(phi), atol=1e-15)
    np.testing.assert_allclose(rgb[:, 2], a + b * np.cos(phi - 2 * math.pi / 3), atol=1e-15)
    # the three shifts sum to 3a: the mean colour is grey a everywhere
    np.testing.assert_allclose(rgb.sum(axis=-1), 3 * a, atol=1e-12)


@pytest.mark.parametrize("scramble", ["permute_fringe", "iid_uniform", "none"])
def test_same_scramble_on_all_channels_decodes_to_phase(scramble):
    pat = make_pattern(PatternConfig(**SMALL, scramble=scramble, a=0.45, b=0.4, seed=7))
    assert pat.rgb.shape == (101, 190, 3) and pat.rgb.dtype == np.float32
    assert pat.phase_rad.shape == (101, 190) and pat.phase_rad.dtype == np.float32
    assert pat.rgb.min() >= 0.05 - 1e-6 and pat.rgb.max() <= 0.85 + 1e-6
    assert np.all(pat.phase_rad > -math.pi) and np.all(pat.phase_rad <= math.pi)
    err = _wrapped_diff(_decode(pat.rgb), pat.phase_rad)
    assert err.max() <= 1e-6


def test_full_size_default_pattern_decodes():
    pat = make_pattern(PatternConfig())
    assert pat.rgb.shape == (720, 1280, 3)
    assert _wrapped_diff(_decode(pat.rgb), pat.phase_rad).max() <= 1e-6


def test_nearest_upsampling_gives_constant_cells():
    cfg = PatternConfig(**SMALL, scramble="iid_uniform", seed=1)
    pat = make_pattern(cfg)
    c = cfg.cell_px
    rows, cols = cfg.shape_cells
    assert (rows, cols) == (34, 64)
    # pad back to whole cells by repeating the last row/column (a cropped cell is still constant)
    pad_h, pad_w = rows * c - cfg.height_px, cols * c - cfg.width_px
    for arr in (pat.phase_rad, pat.rgb):
        pad = [(0, pad_h), (0, pad_w)] + [(0, 0)] * (arr.ndim - 2)
        full = np.pad(arr, pad, mode="edge")
        blocks = full.reshape(rows, c, cols, c, *arr.shape[2:])
        assert np.all(blocks == blocks[:, :1, :, :1]), "a cell is not constant"
    # and neighbouring cells differ (the pattern is not secretly coarser)
    cells = pat.phase_rad[::c, ::c]
    assert np.mean(cells[:, 1:] != cells[:, :-1]) > 0.99


def test_permute_fringe_preserves_phase_multiset_exactly():
    base = dict(**SMALL, period_cells=7.5, seed=3)
    fringe = make_pattern(PatternConfig(**base, scramble="none"))
    scrambled = make_pattern(PatternConfig(**base, scramble="permute_fringe"))
    c = SMALL["cell_px"]
    cells_f = fringe.phase_rad[::c, ::c]
    cells_s = scrambled.phase_rad[::c, ::c]
    assert not np.array_equal(cells_f, cells_s)
    np.testing.assert_array_equal(np.sort(cells_f, axis=None), np.sort(cells_s, axis=None))
    # and the registry function itself, on the cell grid in float64
    rng = np.random.default_rng(0)
    f = SCRAMBLE_METHODS["none"]((20, 30), 6.0, "y", rng)
    s = SCRAMBLE_METHODS["permute_fringe"]((20, 30), 6.0, "y", np.random.default_rng(0))
    assert s.dtype == np.float64 and s.shape == (20, 30)
    np.testing.assert_array_equal(np.sort(f, axis=None), np.sort(s, axis=None))


def test_unscrambled_fringe_is_the_fringe():
    f = SCRAMBLE_METHODS["none"]((3, 10), 4.0, "x", np.random.default_rng(0))
    expected = np.angle(np.exp(2j * math.pi * np.arange(10) / 4.0))
    expected[np.isclose(expected, -math.pi)] = math.pi  # (−π, π]
    np.testing.assert_allclose(f, np.broadcast_to(expected, (3, 10)), atol=1e-12)
    fy = SCRAMBLE_METHODS["none"]((10, 3), 4.0, "y", np.random.default_rng(0))
    np.testing.assert_allclose(fy, np.broadcast_to(expected[:, None], (10, 3)), atol=1e-12)
    # cells one period apart are bit-identical: an integer period gives exactly that many levels
    g = SCRAMBLE_METHODS["none"]((1, 320), 16.0, "x", np.random.default_rng(0))
    assert np.unique(g).size == 16


def test_iid_uniform_is_uniform_in_half_open_interval():
    s = SCRAMBLE_METHODS["iid_uniform"]((200, 300), 16.0, "x", np.random.default_rng(5))
    assert np.all(s > -math.pi) and np.all(s <= math.pi)
    counts, _ = np.histogram(s, bins=12, range=(-math.pi, math.pi))
    expected = s.size / 12
    chi2 = float(np.sum((counts - expected) ** 2 / expected))
    assert chi2 < 40.0  # 11 dof: p ~ 1e-4


def test_deterministic_from_seed_and_different_across_seeds():
    a1 = make_pattern(PatternConfig(**SMALL, seed=11))
    a2 = make_pattern(PatternConfig(**SMALL, seed=11))
    b = make_pattern(PatternConfig(**SMALL, seed=12))
    np.testing.assert_array_equal(a1.rgb, a2.rgb)
    np.testing.assert_array_equal(a1.phase_rad, a2.phase_rad)
    assert np.mean(a1.phase_rad != b.phase_rad) > 0.5


def test_channel_permutation_permutes():
    base = make_pattern(PatternConfig(**SMALL, seed=2))
    perm = (2, 0, 1)
    permuted = make_pattern(PatternConfig(**SMALL, seed=2, channel_permutation=perm))
    for i, src in enumerate(perm):
        np.testing.assert_array_equal(permuted.rgb[..., i], base.rgb[..., src])
    np.testing.assert_array_equal(permuted.phase_rad, base.phase_rad)
    assert not np.array_equal(permuted.rgb, base.rgb)
    # swapping R and B reverses the phase: the decode gives −φ
    swapped = make_pattern(PatternConfig(**SMALL, seed=2, channel_permutation=(2, 1, 0)))
    assert _wrapped_diff(_decode(swapped.rgb), -base.phase_rad.astype(np.float64)).max() <= 1e-6


def test_pattern_is_read_only():
    pat = make_pattern(PatternConfig(**SMALL))
    with pytest.raises(ValueError):
        pat.rgb[0, 0, 0] = 1.0


# ---------------------------------------------------------------------------------------------
# Config validation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"a": 0.3, "b": 0.5}, r"a - b must be >= 0.*a=0\.3, b=0\.5"),
        ({"a": 0.7, "b": 0.5}, r"a \+ b must be <= 1.*a=0\.7, b=0\.5"),
        ({"a": 0.5, "b": 0.0}, r"b \(amplitude\) must be > 0, got b=0\.0"),
        ({"a": 0.5, "b": -0.1}, r"b \(amplitude\) must be > 0, got b=-0\.1"),
    ],
)
def test_intensity_range_errors_name_the_key(kwargs, pattern):
    with pytest.raises(ValidationError, match=pattern):
        PatternConfig(**kwargs)


def test_other_config_errors():
    with pytest.raises(ValidationError, match="channel_permutation"):
        PatternConfig(channel_permutation=(0, 0, 1))
    with pytest.raises(ValidationError, match="cell_px"):
        PatternConfig(cell_px=0)
    with pytest.raises(ValidationError, match="period_cells"):
        PatternConfig(period_cells=float("nan"))
    with pytest.raises(ValidationError, match="fringe_axis"):
        PatternConfig(fringe_axis="z")
    with pytest.raises(ValidationError, match="cel_px"):
        PatternConfig(cel_px=4)  # extra=forbid


def test_unknown_scramble_suggests_close_match():
    with pytest.raises(ValidationError, match=r"scramble[\s\S]*did you mean 'permute_fringe'"):
        PatternConfig(scramble="permute_fringes")
    with pytest.raises(ConfigError, match="did you mean 'iid_uniform'"):
        SCRAMBLE_METHODS.get_method("iid_uniforn", key="pattern.scramble")


# ---------------------------------------------------------------------------------------------
# Quality metrics
# ---------------------------------------------------------------------------------------------


def test_uniqueness_scrambled_much_better_than_fringe():
    kw = dict(window_px=11, min_disp_px=0, max_disp_px=128, n_rows=8, n_cols=24)
    base = dict(width_px=400, height_px=120, cell_px=4, period_cells=16.0, seed=0)
    q_fringe = pattern_quality(make_pattern(PatternConfig(**base, scramble="none")), **kw)
    q_perm = pattern_quality(make_pattern(PatternConfig(**base, scramble="permute_fringe")), **kw)
    q_iid = pattern_quality(make_pattern(PatternConfig(**base, scramble="iid_uniform")), **kw)
    # the fringe repeats every 64 px inside the range: every window has an exact twin
    assert q_fringe.ambiguous_fraction == 1.0
    assert q_fringe.second_best_median == pytest.approx(1.0, abs=1e-9)
    assert q_fringe.ratio_median == pytest.approx(1.0, abs=1e-9)
    for q in (q_perm, q_iid):
        assert q.n_windows == 8 * 24
        assert q.ambiguous_fraction < 0.05
        assert q.ratio_median > 1.4
        assert q.ratio_p5 > 1.15
        assert np.all(q.ratio >= 1.0 - 1e-9)


def test_uniqueness_excludes_only_the_peak_width():
    # within one cell of the true match the ZNCC is high (same cells), so shifts |s| <= cell_px
    # must be left out; a range that holds only those shifts is an error, not a silent 1.0
    pat = make_pattern(PatternConfig(**SMALL, scramble="iid_uniform"))
    with pytest.raises(ConfigError, match="farther than one cell"):
        pattern_quality(pat, min_disp_px=0, max_disp_px=3)
    q = pattern_quality(pat, window_px=9, min_disp_px=0, max_disp_px=4, n_rows=4, n_cols=8)
    assert q.second_best_median < 0.9  # s = 4 > cell_px = 3: already a different cell
    with pytest.raises(ConfigError, match="min_disp_px must be <= max_disp_px"):
        pattern_quality(pat, min_disp_px=10, max_disp_px=5)
    with pytest.raises(ConfigError, match="does not fit"):
        pattern_quality(pat, min_disp_px=0, max_disp_px=500)


def test_histogram_of_permute_fringe_equals_fringe_and_iid_is_flat():
    base = dict(width_px=640, height_px=360, cell_px=4, seed=4)
    q_f = pattern_quality(make_pattern(PatternConfig(**base, scramble="none")), max_disp_px=64)
    q_p = pattern_quality(
        make_pattern(PatternConfig(**base, scramble="permute_fringe")), max_disp_px=64
    )
    q_u = pattern_quality(
        make_pattern(PatternConfig(**base, scramble="iid_uniform")), max_disp_px=64
    )
    np.testing.assert_array_equal(q_f.hist_counts, q_p.hist_counts)
    assert q_p.hist_counts.sum() == 640 * 360 and q_p.hist_counts.size == 36
    assert q_p.n_phase_levels == 16  # period 16 cells: 16 phase levels, some bins empty
    assert math.isinf(q_p.hist_max_min_ratio)
    assert q_u.hist_kl_bits < 0.01 and q_u.hist_max_min_ratio < 1.3


def test_quality_of_the_default_pattern():
    """The full-size default pattern over the paper's disparity range (its run time is a
    benchmark's business, not a test's). Measured: 512 windows, none ambiguous, best/second-best
    ZNCC ratio median 1.90 and 5th percentile 1.47, second-best median 0.53."""
    pat = make_pattern(PatternConfig())
    q = pattern_quality(pat, window_px=11, min_disp_px=0, max_disp_px=300)
    assert q.n_windows >= 300
    assert q.ambiguous_fraction < 0.01
    assert 1.7 < q.ratio_median < 2.1 and q.ratio_p5 > 1.3
    assert q.second_best_median < 0.65


# ---------------------------------------------------------------------------------------------
# Saving and the CLI
# ---------------------------------------------------------------------------------------------


def test_save_pattern_round_trips(tmp_path):
    import cv2
    import OpenEXR
    import yaml

    cfg = PatternConfig(**SMALL, seed=9, channel_permutation=(1, 2, 0))
    pat = make_pattern(cfg)
    names = save_pattern(pat, tmp_path / "p")
    assert set(names.values()) == {
        "pattern.png",
        "pattern_phase.exr",
        "pattern_phase.npy",
        "pattern.yaml",
    }
    bgr = cv2.imread(str(tmp_path / "p" / "pattern.png"), cv2.IMREAD_UNCHANGED)
    assert bgr.dtype == np.uint8 and bgr.shape == (101, 190, 3)
    expected = np.round(pat.rgb.astype(np.float64) * 255.0).astype(np.uint8)
    np.testing.assert_array_equal(bgr[..., ::-1], expected)

    channels = OpenEXR.File(str(tmp_path / "p" / "pattern_phase.exr")).channels()
    assert list(channels) == ["phase"]
    phase = channels["phase"].pixels
    assert phase.dtype == np.float32
    np.testing.assert_array_equal(phase, pat.phase_rad)
    np.testing.assert_array_equal(np.load(tmp_path / "p" / "pattern_phase.npy"), pat.phase_rad)

    data = yaml.safe_load((tmp_path / "p" / "pattern.yaml").read_text())
    assert PatternConfig.model_validate(data) == cfg
    # the saved config rebuilds the same pattern
    np.testing.assert_array_equal(make_pattern(PatternConfig(**data)).rgb, pat.rgb)


def _cli(argv):
    from synth.cli import main

    return main(["pattern", *argv])


def test_cli_writes_pattern_and_report(tmp_path, capsys):
    cfg = tmp_path / "full.yaml"
    cfg.write_text("pattern:\n  width_px: 320\n  height_px: 120\n  seed: 5\nrig: {}\n")
    rc = _cli(["--config", str(cfg), "--out", str(tmp_path / "o"), "--max-disp", "96"])
    out = capsys.readouterr().out
    assert rc == 0
    assert (tmp_path / "o" / "pattern.png").is_file()
    assert (tmp_path / "o" / "pattern_phase.exr").is_file()
    assert "best/second-best ZNCC" in out and "#" in out
    saved = PatternConfig.model_validate(
        __import__("yaml").safe_load((tmp_path / "o" / "pattern.yaml").read_text())
    )
    assert saved == PatternConfig(width_px=320, height_px=120, seed=5)


def test_cli_config_errors_return_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("scramble: permute_frnge\ncel_px: 3\n")
    assert _cli(["--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "did you mean 'permute_fringe'" in err and "did you mean 'cell_px'" in err
    bad.write_text("pattern:\n  a: 0.2\n  b: 0.5\n")
    assert _cli(["--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "a - b must be >= 0" in capsys.readouterr().err
    assert _cli(["--config", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
