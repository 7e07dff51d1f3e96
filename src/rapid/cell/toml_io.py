"""cell.toml reading and writing with validation errors that name the TOML path."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pydantic
import tomli_w

from rapid.cell.spec import CellSpec
from rapid.errors import ConfigError, format_path

__all__ = ["load_cell", "loads_cell", "save_cell", "dumps_cell"]


def loads_cell(text: str, source: str = "<string>") -> CellSpec:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    try:
        return CellSpec.model_validate(data)
    except pydantic.ValidationError as exc:
        problems = "; ".join(f"{format_path(e['loc'])}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"{source}: invalid cell description: {problems}") from None


def load_cell(path: str | Path) -> CellSpec:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read cell description {path}: {exc.strerror}") from None
    return loads_cell(text, source=str(path))


def dumps_cell(spec: CellSpec) -> str:
    return tomli_w.dumps(spec.model_dump(mode="json"))


def save_cell(spec: CellSpec, path: str | Path) -> None:
    Path(path).write_text(dumps_cell(spec))
