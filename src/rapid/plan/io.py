"""Plan JSON in and out, with errors that name the JSON path at fault.

`load_plan(path)` / `loads_plan(text)` / `plan_from_dict(data)` validate everything (types, units,
unit quaternions, unique ids, step references) and raise `PlanError` whose `path` is the first JSON
path at fault (`steps[1].parts[3].pose.orientation`) and whose `errors` lists every problem as
(path, message). `save_plan(plan, path)` writes atomically (temporary file + rename).
"""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path
from typing import Any, NoReturn

import pydantic

from rapid.errors import PlanError, format_path
from rapid.errors import ValidationError as RapidValidationError
from rapid.plan.models import Plan, check_ids
from rapid.plan.pack import PackDescription

__all__ = [
    "format_path",
    "plan_from_dict",
    "loads_plan",
    "load_plan",
    "dumps_plan",
    "save_plan",
    "MAX_PLAN_BYTES",
    "pack_from_dict",
    "loads_pack",
    "load_pack",
    "dumps_pack_toml",
]

MAX_PLAN_BYTES = 64 * 1024 * 1024
"""Plans larger than this are refused before parsing."""


_UNION_TAG = re.compile(r"(fasteners\[\d+\])\.(?:rim|grid|points)(?=\.|\[|$)")
"""Pydantic names the member of a tagged union in its error locations (`fasteners[0].rim.count`);
the document's path has no such step (`fasteners[0].count`)."""


def _problems(exc: pydantic.ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    problems: list[tuple[str, str]] = []
    for err in exc.errors():
        inner = (err.get("ctx") or {}).get("error")
        base = _UNION_TAG.sub(r"\1", format_path(err["loc"]))
        if isinstance(inner, RapidValidationError) and inner.errors:
            # A cross-field check that already knows its own paths (relative to the model it ran on).
            for path, msg in inner.errors:
                if base == "<root>":
                    problems.append((prefix + path, msg))
                else:
                    problems.append((f"{prefix}{base}.{path}" if path else prefix + base, msg))
            continue
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        if err["type"] not in ("missing", "extra_forbidden") and "input" in err:
            shown = repr(err["input"])
            if len(shown) <= 60:
                msg = f"{msg} (got {shown})"
        problems.append((prefix + base, msg))
    return problems


def _raise(problems: list[tuple[str, str]], source: str) -> NoReturn:
    path, msg = problems[0]
    more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
    where = f"{source}: " if source else ""
    raise PlanError(f"{where}{msg}{more}", path=path, errors=problems)


def _as_json_object(data: Any, what: str, source: str) -> str:
    """`data` as JSON text for strict validation; `PlanError` at `<root>` when it is not an
    object or not a JSON document (NaN, a non-JSON type, nested too deeply)."""
    if not isinstance(data, dict):
        _raise([("<root>", f"{what}, got {type(data).__name__}")], source)
    try:
        return json.dumps(data, allow_nan=False)
    except (TypeError, ValueError) as exc:
        _raise([("<root>", f"not a JSON document: {exc}")], source)
    except RecursionError:
        _raise([("<root>", "not a JSON document: nested too deeply")], source)


def plan_from_dict(data: Any, source: str = "") -> Plan:
    """Validate a decoded JSON document as a `Plan`; `PlanError` names every path at fault.

    Validation is strict as JSON is: a string is never a number or a boolean, nor a float an int.
    """
    text = _as_json_object(data, "a plan is a JSON object", source)
    try:
        # Strict JSON validation: "1.5" is not a number and "true" is not a boolean.
        return Plan.model_validate_json(text, strict=True)
    except pydantic.ValidationError as exc:
        problems = _problems(exc)
        seen = {path for path, _ in problems}
        # The cross-field rules run only on a well-typed plan; check what can be read of them
        # here too, so one pass reports every problem.
        problems += [(p, m) for p, m in _raw_cross_check(data) if p not in seen]
        _raise(problems, source)
    except RapidValidationError as exc:  # pragma: no cover - raised outside pydantic's wrapping
        _raise(exc.errors or [(exc.path or "<root>", str(exc))], source)
    raise AssertionError("unreachable")


def _raw_cross_check(data: dict[str, Any]) -> list[tuple[str, str]]:
    """`cross_check` on a plan document that did not validate: ids that are strings only."""
    steps = data.get("steps")
    if not isinstance(steps, list):
        return []
    shell = []
    for step in steps:
        if not isinstance(step, dict):
            shell.append(None)
            continue
        parts = step.get("parts") if isinstance(step.get("parts"), list) else []
        requires = step.get("requires") if isinstance(step.get("requires"), list) else []
        shell.append(
            (
                step.get("id") if isinstance(step.get("id"), str) else None,
                [r if isinstance(r, str) else None for r in requires],
                [
                    p.get("id") if isinstance(p, dict) and isinstance(p.get("id"), str) else None
                    for p in parts
                ],
            )
        )
    return check_ids(shell)


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def _decode(text: str | bytes, source: str) -> Any:
    if len(text) > MAX_PLAN_BYTES:
        _raise([("<root>", f"plan is larger than {MAX_PLAN_BYTES} bytes")], source)
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            _raise([("<root>", f"not UTF-8 at byte {exc.start}")], source)
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except json.JSONDecodeError as exc:
        _raise(
            [("<root>", f"not valid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}")],
            source,
        )
    except ValueError as exc:  # NaN / Infinity, or numbers too long for int()
        _raise([("<root>", f"not valid JSON: {exc}")], source)
    except RecursionError:
        _raise([("<root>", "not valid JSON: nested too deeply")], source)


def loads_plan(text: str | bytes, source: str = "") -> Plan:
    """Parse and validate plan JSON text."""
    return plan_from_dict(_decode(text, source), source)


def load_plan(path: str | os.PathLike[str]) -> Plan:
    """Read and validate a plan JSON file."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise PlanError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return loads_plan(raw, source=str(p))


def dumps_plan(plan: Plan, indent: int | None = 2) -> str:
    """The plan as JSON text (`null` for unknown values, so the layout is always complete)."""
    return plan.model_dump_json(indent=indent) + "\n"


def save_plan(plan: Plan, path: str | os.PathLike[str]) -> Path:
    """Write `plan` to `path` atomically; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    text = dumps_plan(plan)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


# ---- the pack description on its own (pack.toml / pack.json) -------------------------------------
def pack_from_dict(data: Any, source: str = "") -> PackDescription:
    """Validate a decoded pack description (JSON or TOML); `PlanError` lists every problem with
    its path (`fasteners[2].type`), as `plan_from_dict` does for a plan."""
    text = _as_json_object(data, "a pack description is an object", source)
    try:
        return PackDescription.model_validate_json(text, strict=True)
    except pydantic.ValidationError as exc:
        _raise(_problems(exc), source)
    raise AssertionError("unreachable")


def loads_pack(text: str | bytes, source: str = "", *, toml: bool = False) -> PackDescription:
    """Parse and validate a pack description: TOML when `toml`, else JSON."""
    if not toml:
        return pack_from_dict(_decode(text, source), source)
    import tomllib

    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError as exc:
            _raise([("<root>", f"not UTF-8 at byte {exc.start}")], source)
    if len(text) > MAX_PLAN_BYTES:
        _raise([("<root>", f"pack description is larger than {MAX_PLAN_BYTES} bytes")], source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        _raise([("<root>", f"not valid TOML: {exc}")], source)
    return pack_from_dict(data, source)


def load_pack(path: str | os.PathLike[str]) -> PackDescription:
    """Read and validate a pack description file (`.toml`, else JSON)."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise PlanError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return loads_pack(raw, source=str(p), toml=p.suffix.lower() == ".toml")


def _drop_none(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _drop_none(v) for k, v in value.items() if v is not None}
    if isinstance(value, list | tuple):
        return [_drop_none(v) for v in value]
    return value


def dumps_pack_toml(pack: PackDescription) -> str:
    """The description as TOML (unknown values left out: TOML has no null)."""
    import tomli_w

    return tomli_w.dumps(_drop_none(pack.model_dump(mode="json")))
