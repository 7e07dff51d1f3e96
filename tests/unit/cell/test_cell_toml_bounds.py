"""cell.toml is bounded input (rapid.bounds): types as written, no nan / inf, a size limit, UTF-8,
nesting the parser can follow; each refusal is one `ConfigError` naming the file."""

from __future__ import annotations

import pytest

from rapid.cell.spec import CellSpec
from rapid.cell.toml_io import MAX_CELL_BYTES, load_cell, loads_cell
from rapid.errors import ConfigError


def _with(line: str) -> str:
    text = CellSpec.default().to_toml()
    assert "timeout_s = 2.0" in text
    return text.replace("timeout_s = 2.0", line)


def test_the_default_cell_round_trips_and_integers_are_numbers():
    assert loads_cell(CellSpec.default().to_toml()) == CellSpec.default()
    assert loads_cell(_with("timeout_s = 3")).devices.timeout_s == 3.0


@pytest.mark.parametrize(
    "line, message",
    [
        ('timeout_s = "2"', "timeout_s"),
        ("timeout_s = true", "timeout_s"),
        ("timeout_s = nan", "nan and inf"),
        ("timeout_s = inf", "nan and inf"),
        ("timeout_s = 1979-05-27", "invalid cell description"),
    ],
)
def test_a_value_of_the_wrong_type_is_refused(line, message):
    with pytest.raises(ConfigError, match=message):
        loads_cell(_with(line), source="cell.toml")


def test_size_encoding_and_nesting_are_bounded(tmp_path):
    big = tmp_path / "big.toml"
    big.write_bytes(b"#" * (MAX_CELL_BYTES + 1))
    with pytest.raises(ConfigError, match="larger than"):
        load_cell(big)
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"name = '\xff'\n")
    with pytest.raises(ConfigError, match="not UTF-8 at byte 8"):
        load_cell(bad)
    deep = tmp_path / "deep.toml"
    deep.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply|not valid TOML"):
        load_cell(deep)
