"""The built-in defaults and render_configs/default.yaml are one thing (issue 13), and every
shipped preset validates."""

from __future__ import annotations

from pathlib import Path

import pytest

from synth.config import DEFAULT_CONFIG_HEADER, GenerateConfig, config_to_dict, documented_yaml, load_config

REPO = Path(__file__).resolve().parents[1]


def test_default_yaml_is_the_built_in_defaults():
    assert config_to_dict(load_config(REPO / "render_configs" / "default.yaml")) == config_to_dict(load_config(None))
    # and it is the generated, documented dump (regenerate: python -m synth.config --write-default ...)
    text = (REPO / "render_configs" / "default.yaml").read_text(encoding="utf-8")
    assert text == DEFAULT_CONFIG_HEADER + documented_yaml(GenerateConfig()) + "\n"


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "render_configs").glob("*.yaml") if not p.name.startswith("sweep_")))
def test_shipped_presets_validate(name):
    load_config(REPO / "render_configs" / name)
