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

__all__ = ["ioniq5", "ioniq5_pack", "template", "TEMPLATES", "plan_from_pack", "LAYOUTS"]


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
