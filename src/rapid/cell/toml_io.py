"""cell.toml reading and writing with validation errors that name the TOML path.

Reading follows the bounded-input rule (`rapid.bounds`): at most `MAX_CELL_BYTES`, UTF-8, nesting
the TOML parser can follow, and types as written: a string is never a number nor a boolean one
(`timeout_s = "2"` and `timeout_s = true` are refused, not read as 2.0 and 1.0), and TOML's `nan`
and `inf` are refused.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pydantic
import tomli_w

from rapid.bounds import MAX_BODY_BYTES
from rapid.cell.spec import CellSpec
from rapid.errors import ConfigError, format_path

__all__ = ["load_cell", "loads_cell", "save_cell", "dumps_cell", "MAX_CELL_BYTES"]

MAX_CELL_BYTES = MAX_BODY_BYTES
"""The largest cell.toml read [bytes] (a real one is a few kB)."""


def loads_cell(text: str, source: str = "<string>") -> CellSpec:
    if len(text) > MAX_CELL_BYTES:
        raise ConfigError(f"{source}: is larger than {MAX_CELL_BYTES} bytes")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML: nested too deeply") from None
    try:
        # as JSON, strictly: TOML's own types kept (no string or boolean read as a number)
        doc = json.dumps(data, allow_nan=False)
    except ValueError:
        raise ConfigError(f"{source}: nan and inf are not accepted as numbers") from None
    except TypeError as exc:  # a TOML date or time: no field of a cell takes one
        raise ConfigError(f"{source}: invalid cell description: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML: nested too deeply") from None
    try:
        return CellSpec.model_validate_json(doc, strict=True)
    except pydantic.ValidationError as exc:
        problems = "; ".join(f"{format_path(e['loc'])}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"{source}: invalid cell description: {problems}") from None


def load_cell(path: str | Path) -> CellSpec:
    path = Path(path)
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_CELL_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read cell description {path}: {exc.strerror}") from None
    if len(raw) > MAX_CELL_BYTES:
        raise ConfigError(f"{path}: is larger than {MAX_CELL_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not UTF-8 at byte {exc.start}") from None
    return loads_cell(text, source=str(path))


def dumps_cell(spec: CellSpec) -> str:
    return tomli_w.dumps(spec.model_dump(mode="json"))


def save_cell(spec: CellSpec, path: str | Path) -> None:
    Path(path).write_text(dumps_cell(spec))
