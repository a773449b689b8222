"""The rig configuration file: the example loads; mistakes are named with file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig.config import ConfigError, RigConfig, load_rig_config

EXAMPLE = Path(__file__).resolve().parents[1] / "docs" / "rig.example.toml"


def test_the_example_real_bench_loads() -> None:
    config = load_rig_config(EXAMPLE)
    assert config.stage.port == "/dev/ttyUSB0"
    assert config.injection.workspace_y_um.max == 300.0
    assert config.pump.suction.pa_per_ul == 100.0
    assert not config.is_emulated


def test_defaults_are_the_emulated_bench() -> None:
    assert RigConfig().is_emulated


@pytest.mark.parametrize(
    "text, words",
    [
        ("[stage]\nbaud = 9600\n", ["unknown key", "stage", "baud"]),
        ("[stage]\nbaudrate = 'fast'\n", ["stage.baudrate"]),
        ("[injection]\nworkspace_x_um = [10, -10]\n", ["injection.workspace_x_um", "above max"]),
        ("[pump.suction]\npa_per_ul = true\n", ["pump.suction.pa_per_ul"]),
        ("[stage\n", ["not valid TOML"]),
    ],
)
def test_mistakes_name_the_file_and_the_key(tmp_path, text: str, words: list[str]) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_rig_config(path)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message


def test_a_missing_file_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ConfigError, match="cannot read"):
        load_rig_config(tmp_path / "nope.toml")
