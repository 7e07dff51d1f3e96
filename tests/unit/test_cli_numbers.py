"""Numbers on the command line are numbers (rapid.bounds' rule): every float option refuses nan
and inf in one usage line, and the twin pack's seed is a 32-bit unsigned integer."""

from __future__ import annotations

import argparse

import pytest

from rapid.cli import build_parser, main


def _float_options(parser: argparse.ArgumentParser, prefix: str = "rapid"):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _float_options(sub, f"{prefix} {name}")
        elif action.option_strings and getattr(action.type, "__name__", "") in (
            "float",
            "finite_float",
        ):
            yield prefix, action


def test_every_float_option_is_read_as_a_finite_number():
    found = list(_float_options(build_parser()))
    assert found  # --duration, --height, --temperature, ...
    for where, action in found:
        assert action.type.__name__ == "finite_float", f"{where} {action.option_strings}"


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "1e999", "x"])
def test_a_non_finite_number_is_one_usage_line(value, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sim", "up", "--duration", value])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "argument --duration" in err and "Traceback" not in err


@pytest.mark.parametrize("seed", ["-1", str(2**32)])
def test_the_pack_seed_is_checked_before_anything_runs(seed, tmp_path, capsys):
    assert main(["demo", "--seed", seed, "--out", str(tmp_path / "d")]) == 2
    assert "--seed must be in [0, 4294967295]" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
