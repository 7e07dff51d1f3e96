"""`rapid plan new|validate|show|schema|import|export`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rapid.cell.cli import add_cell_argument, load_cell_arg

__all__ = ["register", "write_output"]

_TRANSFORMS = ("research", "fit", "identity")


def write_output(text: str, output: str | None) -> None:
    """Write `text` to the file `output` (atomically), or to stdout when it is None or '-'."""
    if output in (None, "-"):
        sys.stdout.write(text)
        return
    import os
    import tempfile

    p = Path(output)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    print(f"wrote {p}", file=sys.stderr)


def register(sub: argparse._SubParsersAction) -> None:
    plan = sub.add_parser("plan", help="create, check, show and convert disassembly plans")
    psub = plan.add_subparsers(dest="plan_command", metavar="ACTION")
    psub.required = True

    new = psub.add_parser("new", help="a plan from a template")
    new.add_argument("--template", default="ioniq5", help="template name (default: ioniq5)")
    new.add_argument("-o", "--output", default=None, help="plan JSON file (default: stdout)")
    add_cell_argument(new)
    new.set_defaults(handler=_new)

    val = psub.add_parser("validate", help="check a plan file; problems name their JSON path")
    val.add_argument("file")
    val.set_defaults(handler=_validate)

    show = psub.add_parser("show", help="a readable table per step: counts and states")
    show.add_argument("file")
    show.set_defaults(handler=_show)

    schema = psub.add_parser("schema", help="print the plan's JSON Schema")
    schema.add_argument("-o", "--output", default=None)
    schema.set_defaults(handler=_schema)

    imp = psub.add_parser("import", help="a plan from another system's file")
    imp.add_argument("--format", required=True, choices=["arpa"], help="arpa: the research system")
    imp.add_argument("file", help="parts list {'Nut_0': [x,y,z]} or inventory {'Nut_0': {...}}")
    imp.add_argument("-o", "--output", default=None, help="plan JSON file (default: stdout)")
    imp.add_argument("--id", default="arpa-import", help="plan id (default: arpa-import)")
    imp.add_argument("--name", default=None, help="plan name")
    imp.add_argument(
        "--transform",
        choices=_TRANSFORMS,
        default="research",
        help="arpa frame -> battery frame: the research cell's (default), fitted to this file, "
        "or identity (positions already in the battery frame)",
    )
    add_cell_argument(imp)
    imp.set_defaults(handler=_import)

    exp = psub.add_parser("export", help="a plan in another system's format")
    exp.add_argument("--format", required=True, choices=["arpa"])
    exp.add_argument("file", help="plan JSON file")
    exp.add_argument("-o", "--output", default=None, help="output file (default: stdout)")
    exp.add_argument(
        "--as",
        dest="layout",
        choices=["inventory", "parts-list"],
        default="inventory",
        help="inventory {'Nut_0': {'location': [...], 'is_removed': ...}} or parts list",
    )
    exp.add_argument("--step", action="append", default=None, help="only these step ids")
    exp.add_argument("--transform", choices=("research", "identity"), default="research")
    add_cell_argument(exp)
    exp.set_defaults(handler=_export)


def _new(args: argparse.Namespace) -> int:
    from rapid.plan.io import dumps_plan
    from rapid.plan.templates import template

    plan = template(args.template, load_cell_arg(args))
    write_output(dumps_plan(plan), args.output)
    return 0


def _validate(args: argparse.Namespace) -> int:
    from rapid.errors import PlanError
    from rapid.plan.io import load_plan

    try:
        plan = load_plan(args.file)
    except PlanError as exc:
        problems = exc.errors or [(exc.path, str(exc))]
        print(f"{args.file}: invalid plan, {len(problems)} problem(s):", file=sys.stderr)
        for path, msg in problems:
            print(f"  {path}: {msg}", file=sys.stderr)
        return 1
    registered = sum(p.registered for p in plan.parts())
    print(
        f"{args.file}: ok: plan '{plan.id}', {len(plan.steps)} steps, {plan.count()} parts "
        f"({registered} with a pose, frame '{plan.frame}')"
    )
    return 0


def _show(args: argparse.Namespace) -> int:
    from rapid.plan.io import load_plan
    from rapid.plan.show import console, plan_table

    console().print(plan_table(load_plan(args.file)))
    return 0


def _schema(args: argparse.Namespace) -> int:
    from rapid.plan.schema import plan_json_schema

    write_output(json.dumps(plan_json_schema(), indent=2) + "\n", args.output)
    return 0


def _transform(name: str, spec, points=None):
    import numpy as np

    from rapid.plan.arpa import fit_transform, research_cell_transform

    height = float(spec.battery.size_m[2])
    if name == "research":
        return research_cell_transform(height)
    if name == "fit":
        return fit_transform(np.asarray(points), height)
    return np.eye(4)


def _import(args: argparse.Namespace) -> int:
    from rapid.errors import PlanError
    from rapid.plan.arpa import arpa_to_plan, loads_arpa
    from rapid.plan.io import dumps_plan

    try:
        raw = Path(args.file).read_bytes()
    except OSError as exc:
        raise PlanError(f"{args.file}: cannot read: {exc.strerror or exc}") from None
    fmt, entries = loads_arpa(raw, source=args.file)
    T = _transform(args.transform, load_cell_arg(args), [e.p for e in entries])
    plan = arpa_to_plan(
        entries,
        T,
        plan_id=args.id,
        name=args.name or f"imported from {Path(args.file).name}",
        source=f"{args.file} ({fmt.replace('_', ' ')}, transform {args.transform})",
    )
    write_output(dumps_plan(plan), args.output)
    print(f"imported {len(entries)} entries ({fmt.replace('_', ' ')})", file=sys.stderr)
    return 0


def _export(args: argparse.Namespace) -> int:
    from rapid.plan.arpa import plan_to_arpa
    from rapid.plan.io import load_plan

    plan = load_plan(args.file)
    T = _transform(args.transform, load_cell_arg(args))
    layout = "parts_list" if args.layout == "parts-list" else "inventory"
    doc, skipped = plan_to_arpa(plan, T, layout, args.step)
    write_output(json.dumps(doc, indent=4) + "\n", args.output)
    if skipped:
        print(
            f"left out {len(skipped)} part(s) without a pose (not registered yet)", file=sys.stderr
        )
    return 0
