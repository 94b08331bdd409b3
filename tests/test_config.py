"""Configuration: TOML round trip, documented fields, clear errors for typos."""

from __future__ import annotations

import pytest

from omip_py.config import Config, config_toml, describe_fields, load_config
from omip_py.errors import ConfigError


def test_every_setting_is_documented():
    undocumented = [f"[{t}] {n}" for t, n, _, meaning in describe_fields() if not meaning]
    assert not undocumented


def test_toml_of_the_defaults_loads_back_to_the_defaults(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(config_toml())
    assert load_config(path) == Config()


def test_a_setting_changes_only_itself(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[features]\nmax_features = 500\n[joints]\nrefine = false\n")
    cfg = load_config(path)
    assert cfg.features.max_features == 500 and cfg.joints.refine is False
    assert cfg.rigid_bodies == Config().rigid_bodies


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("[features]\nmax_featurs = 5\n", "max_featurs"),
        ("[featurse]\n", "featurse"),
        ("[joints]\nrefine = 1\n", "true or false"),
        ("[features]\nmax_features = 'many'\n", "must be a number"),
        ("[features\n", "not valid TOML"),
    ],
)
def test_bad_config_names_the_problem(tmp_path, text, needle):
    path = tmp_path / "c.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_config(path)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "nope.toml")


def test_configuration_reference_is_up_to_date():
    """docs/configuration.md lists every setting with its current default and meaning."""
    from pathlib import Path

    from omip_py.config import config_markdown

    doc = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"
    assert doc.read_text() == config_markdown(), (
        "regenerate it: python -c 'from omip_py.config import config_markdown; "
        "print(config_markdown(), end=\"\")' > docs/configuration.md"
    )
