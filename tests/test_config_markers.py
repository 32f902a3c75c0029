"""What a config field declares once (render time or after it) and what follows from it: the render
fingerprint, the sweep's refusals and the sweepable keys; registry names, non-finite values,
duplicate YAML keys and config overlays (``--set-file``)."""

from __future__ import annotations

import pytest

from synth.config import GenerateConfig, config_from_dict, load_config
from synth.config_base import Acts, marker_at, render_fingerprint, sweepable_paths
from synth.errors import ConfigError, InputFileError


def test_markers_inherit_down_the_sections():
    assert marker_at(GenerateConfig, ("rig", "baseline_m"))[0].acts is Acts.RENDER
    assert marker_at(GenerateConfig, ("camera", "sensor", "crosstalk"))[0].acts is Acts.POST_RENDER
    # a post-render field inside a rendered section, and a dataset section with post-render fields
    m, where = marker_at(GenerateConfig, ("rig", "projector", "sequence", "start_phase"))
    # after the render, but at render time for the model dlp_bitplane (issue 21)
    assert where == "rig.projector.sequence" and m.when == "renders_bitplanes"
    assert not GenerateConfig().rig.projector.sequence.renders_bitplanes
    assert marker_at(GenerateConfig, ("rig", "projector", "response", "gain"))[0].acts is Acts.POST_RENDER
    assert marker_at(GenerateConfig, ("rig", "projector", "response", "gamma"))[0].acts is Acts.RENDER
    assert marker_at(GenerateConfig, ("export", "write_raw"))[0].acts is Acts.POST_RENDER
    assert marker_at(GenerateConfig, ("export", "pass_encoding"))[0].acts is Acts.DATASET
    # inside a mapping-typed field: that field's marker
    assert marker_at(GenerateConfig, ("scene", "object_families", "blob"))[0].acts is Acts.RENDER
    assert marker_at(GenerateConfig, ("camera", "sensor", "no_such_key")) is None


def test_the_fingerprint_holds_exactly_the_render_time_fields():
    base = GenerateConfig()
    fp = render_fingerprint(base)
    assert fp["rig.baseline_m"] == 0.165 and fp["seed"] == 0 and "render.projector_spp" in fp
    assert not any(k.startswith(("camera.sensor.", "camera.isp.", "ppn.")) for k in fp)
    assert not any(k.startswith("rig.projector.sequence.") for k in fp) and "rig.projector.response.gain" not in fp
    # a post-render change leaves it, a render-time one moves it
    same = load_config(None, ["camera.sensor.crosstalk=0.05", "rig.projector.response.gain=[1.1,1,1]",
                              "camera.optics.f_number=2.8", "ppn.decoder=paper"])
    assert same.render_fingerprint() == fp
    other = load_config(None, ["rig.projector.response.gamma=2.0"])
    assert other.render_fingerprint() != fp
    # the thin lens's aperture is rendered only with defocus: render (render_if)
    rendered = load_config(None, ["camera.optics.defocus=render"])
    assert rendered.render_fingerprint()["camera.optics.f_number"] == 4.0
    moved = load_config(None, ["camera.optics.defocus=render", "camera.optics.f_number=2.8"])
    assert moved.render_fingerprint() != rendered.render_fingerprint()


def test_sweepable_keys_come_from_the_markers():
    keys = set(sweepable_paths(GenerateConfig))
    assert {"camera.sensor.crosstalk", "camera.isp.demosaic", "ppn.decoder", "rig.projector.response.gain",
            "rig.projector.sequence.start_phase", "export.write_raw", "camera.optics.f_number"} <= keys
    assert not any(k.startswith(("scene.", "render.", "pattern.")) for k in keys)
    assert "rig.baseline_m" not in keys and "seed" not in keys and "export.pass_encoding" not in keys


@pytest.mark.parametrize("override, key", [("camera.sensor.exposure_s=.inf", "camera.sensor.exposure_s"),
                                           ("rig.projector.response.gain=[1, .nan, 1]", "rig.projector.response.gain"),
                                           ("scene.z_range_m=[0.5, .inf]", "scene.z_range_m"),
                                           ("render.gt_tolerance_px=.nan", "render.gt_tolerance_px")])
def test_non_finite_values_are_refused_with_the_key(override, key):
    with pytest.raises(ConfigError, match=rf"{key}.*finite"):
        load_config(None, [override])


def test_registry_names_are_checked_with_their_key_path():
    with pytest.raises(ConfigError, match=r"camera\.isp\.demosaic: unknown demosaic.*'bilinar'.*did you mean 'bilinear'"):
        config_from_dict({"camera": {"isp": {"demosaic": "bilinar"}}})
    with pytest.raises(ConfigError, match=r"render\.projector_spectral: unknown"):
        config_from_dict({"render": {"projector_spectral": "prim"}})


def test_duplicate_yaml_keys_name_both_lines(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("seed: 1\nrig:\n  baseline_m: 0.1\n  baseline_m: 0.2\n")
    with pytest.raises(InputFileError, match=r"duplicate key 'baseline_m' \(line 3 and line 4\)"):
        load_config(p)
    p.write_text("seed: 1\nrig: {}\nseed: 2\n")
    with pytest.raises(InputFileError, match=r"duplicate key 'seed' \(line 1 and line 3\)"):
        load_config(p)


def test_set_file_overlays_nested_and_dotted_keys_before_set(tmp_path):
    over = tmp_path / "fitted.yaml"
    over.write_text("rig.projector.response.gamma: 2.31\ncamera:\n  sensor:\n    dark_noise_e: 6.5\n")
    cfg = load_config(None, ["camera.sensor.dark_noise_e=7.0"], [over])
    assert cfg.rig.projector.response.gamma == 2.31 and cfg.camera.sensor.dark_noise_e == 7.0
    cfg = load_config(None, [], [over])
    assert cfg.camera.sensor.dark_noise_e == 6.5 and cfg.camera.sensor.gain_dn_per_e == GenerateConfig().camera.sensor.gain_dn_per_e
    bad = tmp_path / "bad.yaml"
    bad.write_text("camera.sensor.dark_noise_e: -1\n")
    with pytest.raises(ConfigError, match=r"--set-file .*bad\.yaml.*camera\.sensor\.dark_noise_e"):
        load_config(None, [], [bad])
