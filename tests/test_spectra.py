"""Spectra: shipped CSV tables (labelled approximations, regenerated from code) and
colour-science lookups."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from synth.rig import spectra
from synth.errors import ConfigError

REPO_SPECTRA = Path(__file__).resolve().parents[1] / "spectra"
SHIPPED = ("camera_qe_imx249_approx", "projector_led_approx")


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_csv_parses_on_grid_and_is_labelled(name):
    assert (REPO_SPECTRA / f"{name}.csv").is_file()
    t = spectra.load_spectral_table(name)
    assert t.name == name
    assert t.kind == "approximation"
    assert "APPROXIMATION" in t.provenance and "write_parametric_spectra" in t.provenance
    assert t.units
    np.testing.assert_array_equal(t.wavelength_nm, np.arange(360.0, 831.0, 5.0))
    assert t.wavelength_nm.dtype == np.float64 and t.values.dtype == np.float64
    assert t.values.shape == (95, 3)
    assert np.all(np.isfinite(t.values)) and np.all(t.values >= 0)
    text = (REPO_SPECTRA / f"{name}.csv").read_text()
    header = [ln for ln in text.splitlines() if ln.startswith("#")]
    for key in ("name:", "kind: approximation", "provenance:", "units:"):
        assert any(key in ln for ln in header), key


def test_regenerates_byte_identically(tmp_path):
    written = spectra.write_parametric_spectra(tmp_path)
    assert sorted(p.name for p in written) == sorted(f"{n}.csv" for n in SHIPPED)
    for p in written:
        assert p.read_bytes() == (REPO_SPECTRA / p.name).read_bytes(), p.name


def test_env_override_and_cache(tmp_path, monkeypatch):
    spectra.write_parametric_spectra(tmp_path)
    monkeypatch.setenv("SYNTH_SPECTRA_DIR", str(tmp_path))
    assert spectra.spectra_dir() == tmp_path.resolve()
    a = spectra.camera_qe()
    assert spectra.camera_qe() is a  # cached
    assert not a.values.flags.writeable


def test_unknown_table_lists_available():
    with pytest.raises(ConfigError, match="camera_qe_imx249_approx"):
        spectra.load_spectral_table("camera_qe_imx294_aprox")


def test_projector_spds_integrate_to_one_and_peak_where_stated():
    t = spectra.projector_spds()
    assert t.columns == ("spd_r", "spd_g", "spd_b")
    integrals = np.trapezoid(t.values, t.wavelength_nm, axis=0)
    np.testing.assert_allclose(integrals, 1.0, atol=1e-6)
    peaks = t.wavelength_nm[np.argmax(t.values, axis=0)]
    np.testing.assert_array_equal(peaks, [625.0, 525.0, 455.0])
    # FWHM from a fine resampling of the tabulated values (coarse 5 nm grid: loose tolerance)
    fine = np.arange(360.0, 830.0, 0.1)
    for k, fwhm in enumerate((18.0, 35.0, 20.0)):
        v = spectra.resample(t.wavelength_nm, t.values[:, k], fine)
        above = fine[v >= v.max() / 2]
        assert abs((above[-1] - above[0]) - fwhm) < 4.0


def test_projector_green_is_skewed_red():
    t = spectra.projector_spds()
    g = t.column("spd_g")
    wl = t.wavelength_nm
    i = int(np.argmax(g))
    assert g[wl == wl[i] + 20][0] > g[wl == wl[i] - 20][0]


def test_camera_qe_range_peaks_and_crosstalk():
    t = spectra.camera_qe()
    assert t.columns == ("qe_r", "qe_g", "qe_b")
    wl, q = t.wavelength_nm, t.values
    assert np.all(q >= 0) and np.all(q <= 1)
    peak_wl = wl[np.argmax(q, axis=0)]
    assert 585 <= peak_wl[0] <= 625
    assert 515 <= peak_wl[1] <= 545
    assert 445 <= peak_wl[2] <= 475
    assert 0.6 <= q[:, 1].max() <= 0.7
    assert q[:, 0].max() < q[:, 1].max() and q[:, 2].max() < q[:, 1].max()
    r, g, b = q.T
    # overlap (crosstalk) between neighbouring channels is present, but each is dominant in its band
    assert np.trapezoid(g * r, wl) > 1.0
    assert np.trapezoid(g * b, wl) > 1.0
    at = lambda lam: q[wl == lam][0]  # noqa: E731
    assert at(610)[0] > at(610)[1] > 0.05 and at(530)[1] > max(at(530)[0], at(530)[2])
    assert at(460)[2] > at(460)[1] > 0.05
    # IR-cut filter near 650 nm: NIR is gone
    assert np.all(q[wl >= 700] < 1e-3)
    assert at(650)[0] < 0.5 * q[:, 0].max()


def test_table_column_lookup_error():
    with pytest.raises(ConfigError, match="qe_r"):
        spectra.camera_qe().column("qe_x")


@pytest.mark.parametrize("name", ["D65", "A", "FL2", "FL11", "LED-B3", "E"])
def test_illuminants_on_grid_normalised_at_560(name):
    wl, v = spectra.illuminant_sd(name)
    np.testing.assert_array_equal(wl, spectra.WAVELENGTH_GRID_NM)
    assert v.shape == (95,) and np.all(np.isfinite(v)) and np.all(v >= 0)
    assert v[wl == 560][0] == pytest.approx(1.0, abs=1e-12)


def test_illuminant_shapes_are_physical():
    wl, a = spectra.illuminant_sd("A")
    assert a[wl == 700][0] > a[wl == 450][0]  # tungsten rises to the red
    _, e = spectra.illuminant_sd("E")
    np.testing.assert_allclose(e, 1.0)


def test_unknown_illuminant_raises_with_hint():
    with pytest.raises(ConfigError, match="D65"):
        spectra.illuminant_sd("D56")


def test_colorchecker_reflectances_in_unit_range():
    names = spectra.patch_names()
    assert len(names) == 24
    for chart in spectra.COLORCHECKER_CHARTS:
        for n in spectra.patch_names(chart):
            wl, r = spectra.colorchecker_reflectance(n, chart)
            assert wl.shape == r.shape == (95,)
            assert np.all(r >= 0) and np.all(r <= 1)
    _, red = spectra.colorchecker_reflectance("Red")  # case-insensitive
    assert red[spectra.WAVELENGTH_GRID_NM == 650][0] > 3 * red[spectra.WAVELENGTH_GRID_NM == 450][0]


def test_unknown_patch_and_chart_raise():
    with pytest.raises(ConfigError, match="dark skin"):
        spectra.colorchecker_reflectance("dark skn")
    with pytest.raises(ConfigError, match="BabelColor"):
        spectra.patch_names("X-Rite 2014")


def test_smooth_random_reflectance_bounds_determinism_smoothness():
    for seed in range(50):
        wl, r = spectra.smooth_random_reflectance(np.random.default_rng(seed))
        assert r.shape == (95,)
        assert np.all(r >= 0.02) and np.all(r <= 0.95)
        # smooth: second differences small compared with the range
        assert np.max(np.abs(np.diff(r, 2))) < 0.1
    _, a = spectra.smooth_random_reflectance(np.random.default_rng(7))
    _, b = spectra.smooth_random_reflectance(np.random.default_rng(7))
    _, c = spectra.smooth_random_reflectance(np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_resample_linear_and_multichannel():
    wl = np.array([400.0, 500.0, 600.0])
    v = np.array([[0.0, 1.0], [1.0, 1.0], [0.0, 3.0]])
    out = spectra.resample(wl, v, [350.0, 450.0, 550.0, 700.0])
    np.testing.assert_allclose(out, [[0.0, 1.0], [0.5, 1.0], [0.5, 2.0], [0.0, 3.0]])
    with pytest.raises(ConfigError):
        spectra.resample([500.0, 400.0], [1.0, 2.0], [450.0])
    with pytest.raises(ConfigError):
        spectra.resample([400.0, 500.0], [np.nan, 2.0], [450.0])
