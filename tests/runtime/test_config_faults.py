"""Configuration faults (issue 21): NaN and infinity, binary and unreadable files."""

from __future__ import annotations

import pytest

from colorglove.runtime.config import resolve
from colorglove.runtime.errors import ConfigError


@pytest.mark.parametrize("text", ["hand.scale=nan", "render.distance_mm=inf", "synth.fps=-inf"])
def test_non_finite_values_are_rejected(text):
    with pytest.raises(ConfigError, match="finite"):
        resolve("small", [text])


def test_a_binary_toml_is_a_config_error(tmp_path):
    p = tmp_path / "x.toml"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match="not a text"):
        resolve(str(p))


def test_a_folder_named_toml_is_a_config_error(tmp_path):
    (tmp_path / "x.toml").mkdir()
    with pytest.raises(ConfigError):
        resolve(str(tmp_path / "x.toml"))
