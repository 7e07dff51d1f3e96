"""Plan templates: `ioniq5()` (Hyundai Ioniq 5, the research cell's pack).

from rapid.plan.templates import ioniq5, template
plan = ioniq5()            # or template("ioniq5")
"""

from __future__ import annotations

from collections.abc import Callable

from rapid.cell.spec import CellSpec
from rapid.errors import PlanError
from rapid.plan.models import Plan
from rapid.plan.templates.hyundai_ioniq5 import ioniq5

__all__ = ["ioniq5", "template", "TEMPLATES"]

TEMPLATES: dict[str, Callable[..., Plan]] = {"ioniq5": ioniq5}


def template(name: str, spec: CellSpec | None = None) -> Plan:
    """The template `name` (see `TEMPLATES`)."""
    try:
        factory = TEMPLATES[name]
    except KeyError:
        raise PlanError(f"unknown template {name!r}; templates are {sorted(TEMPLATES)}") from None
    return factory(spec)
