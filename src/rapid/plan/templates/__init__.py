"""Plan templates: `ioniq5()` (Hyundai Ioniq 5, the research cell's pack), the generic pack
generator and the named synthetic layouts (`rapid.plan.templates.packs`).

from rapid.plan.templates import ioniq5, template
plan = ioniq5()                                # or template("ioniq5")
plan = template("generic", seed=3, length_m=1.8)
plan = template("compact_stepped")            # a named synthetic layout
"""

from __future__ import annotations

from collections.abc import Callable

from rapid.cell.spec import CellSpec
from rapid.errors import PlanError
from rapid.plan.models import Plan
from rapid.plan.templates.hyundai_ioniq5 import ioniq5, ioniq5_pack
from rapid.plan.templates.packs import LAYOUTS, generic_plan, layout, plan_from_pack

__all__ = [
    "ioniq5",
    "ioniq5_pack",
    "template",
    "TEMPLATES",
    "plan_from_pack",
    "LAYOUTS",
    "plan_for",
]


def _generic(spec: CellSpec | None = None, **params) -> Plan:
    del spec  # the pack's outline is its own; the cell keeps the placement
    return generic_plan(**params)


def _layout(name: str) -> Callable[..., Plan]:
    def build(spec: CellSpec | None = None) -> Plan:
        del spec
        return layout(name)

    return build


TEMPLATES: dict[str, Callable[..., Plan]] = {
    "ioniq5": ioniq5,
    "generic": _generic,
    **{name: _layout(name) for name in LAYOUTS},
}


def template(name: str, spec: CellSpec | None = None, **params) -> Plan:
    """The template `name` (see `TEMPLATES`); `params` go to the generic generator (`seed`,
    `length_m`, ...: `rapid.plan.templates.packs.generic_pack`)."""
    try:
        factory = TEMPLATES[name]
    except KeyError:
        raise PlanError(f"unknown template {name!r}; templates are {sorted(TEMPLATES)}") from None
    if params and name != "generic":
        raise PlanError(
            f"template {name!r} takes no parameters (got {sorted(params)}); only 'generic' does"
        )
    return factory(spec, **params)


def plan_for(source: str, spec: CellSpec | None = None) -> Plan:
    """A plan named by a short text, as commands take it (`--pack`): a template name
    (`ioniq5`, `compact_stepped`, ...), `generic:S` (the generic pack of seed S), a pack
    description file (`.toml`, or `.json` holding a `rapid.pack/1`) or a plan JSON file."""
    from pathlib import Path

    if source in TEMPLATES:
        return template(source, spec)
    if source.startswith("generic:"):
        try:
            seed = int(source[len("generic:") :])
        except ValueError:
            raise PlanError(f"{source!r}: generic:S needs an integer seed") from None
        return template("generic", spec, seed=seed)
    path = Path(source)
    if not path.exists():
        raise PlanError(
            f"{source!r} is no template ({sorted(TEMPLATES)}, generic:S) nor an existing file"
        )
    from rapid.plan.io import load_pack, load_plan

    if path.suffix.lower() == ".toml":
        return plan_from_pack(load_pack(path))
    import json

    try:
        head = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        head = None
    if isinstance(head, dict) and head.get("format") == "rapid.pack/1":
        return plan_from_pack(load_pack(path))
    return load_plan(path)
