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

    new = psub.add_parser(
        "new",
        help="a plan from a template or a pack description",
        description="A plan from a template (ioniq5; generic: a pack generated from a few "
        "numbers, seeded; the named synthetic layouts) or from a pack description "
        "(--pack pack.toml). Writes nothing when the description or a number is wrong.",
    )
    new.add_argument(
        "--template",
        default=None,
        help="ioniq5 (default), generic, compact_stepped, long_recessed",
    )
    new.add_argument("--pack", default=None, help="a pack description (.toml or .json)")
    new.add_argument("-o", "--output", default=None, help="plan JSON file (default: stdout)")
    new.add_argument(
        "--pack-out", default=None, help="also write the pack description as TOML (to edit)"
    )
    gen = new.add_argument_group("generic template (unset numbers are drawn from --seed)")
    gen.add_argument("--seed", type=int, default=None, help="generic: the seed (default 0)")
    gen.add_argument("--length", type=float, default=None, help="pack length [m]")
    gen.add_argument("--width", type=float, default=None, help="pack width [m]")
    gen.add_argument("--flange-height", type=float, default=None, help="rim flange height [m]")
    gen.add_argument("--rim-pitch", type=float, default=None, help="rim fastener spacing [m]")
    gen.add_argument("--rim-count", type=int, default=None, help="rim fasteners in all")
    gen.add_argument("--rim-inset", type=float, default=None, help="rim fasteners' inset [m]")
    gen.add_argument("--inner-rows", type=int, default=None, help="inner fastener rows")
    gen.add_argument("--inner-columns", type=int, default=None, help="fasteners per inner row")
    gen.add_argument("--mix", default=None, help="fastener shares, e.g. screw=0.5,nut=0.3,bolt=0.2")
    gen.add_argument(
        "--panel-heights",
        default=None,
        help="raised panels' heights above the main panel [m], comma-separated ('' for none)",
    )
    gen.add_argument(
        "--recess", action=argparse.BooleanOptionalAction, default=None, help="a recessed channel"
    )
    add_cell_argument(new)
    new.set_defaults(handler=_new)

    pschema = psub.add_parser("pack-schema", help="print the pack description's JSON Schema")
    pschema.add_argument("-o", "--output", default=None)
    pschema.set_defaults(handler=_pack_schema)

    pval = psub.add_parser(
        "pack-validate", help="check a pack description; problems name their path"
    )
    pval.add_argument("file")
    pval.set_defaults(handler=_pack_validate)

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


_GENERIC_FLAGS = {
    "seed": "seed",
    "length": "length_m",
    "width": "width_m",
    "flange_height": "flange_z_m",
    "rim_pitch": "rim_pitch_m",
    "rim_count": "rim_count",
    "rim_inset": "rim_inset_m",
    "inner_rows": "inner_rows",
    "inner_columns": "inner_columns",
    "mix": "mix",
    "panel_heights": "panel_heights_m",
    "recess": "recess",
}


def _generic_params(args: argparse.Namespace) -> dict:
    from rapid.errors import PlanError

    params = {}
    for flag, name in _GENERIC_FLAGS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        if flag == "mix":
            mix = {}
            for item in value.split(","):
                kind, sep, share = item.partition("=")
                try:
                    mix[kind.strip()] = float(share)
                except ValueError:
                    raise PlanError(
                        f"--mix: {item!r} is not kind=share (e.g. screw=0.5,nut=0.3,bolt=0.2)",
                        path="--mix",
                    ) from None
                if not sep:
                    raise PlanError(f"--mix: {item!r} is not kind=share", path="--mix")
            value = mix
        elif flag == "panel_heights":
            try:
                value = [float(v) for v in value.split(",") if v.strip()]
            except ValueError:
                raise PlanError(
                    f"--panel-heights: {value!r} is not a list of numbers", path="--panel-heights"
                ) from None
        params[name] = value
    return params


def _print_problems(what: str, exc) -> None:
    problems = exc.errors or [(exc.path or "<root>", str(exc))]
    print(f"{what}, {len(problems)} problem(s):", file=sys.stderr)
    for path, msg in problems:
        print(f"  {path}: {msg}", file=sys.stderr)


def _new(args: argparse.Namespace) -> int:
    from rapid.errors import PlanError
    from rapid.plan.io import dumps_pack_toml, dumps_plan, load_pack
    from rapid.plan.templates import plan_from_pack, template

    name = args.template or "ioniq5"
    try:
        params = _generic_params(args)
        name = args.template or ("generic" if params else "ioniq5")
        if args.pack is not None:
            if args.template is not None or params:
                raise PlanError("--pack takes no --template nor generic numbers", path="--pack")
            plan = plan_from_pack(load_pack(args.pack))
        else:
            if params and name != "generic":
                raise PlanError(
                    f"--seed and the generic numbers are for --template generic, not {name!r}",
                    path="--template",
                )
            plan = template(name, load_cell_arg(args), **params)
    except PlanError as exc:
        _print_problems(f"{args.pack or name}: no plan written", exc)
        return 1
    # both outputs are ready before either is written
    text = dumps_plan(plan)
    pack_text = dumps_pack_toml(plan.pack) if args.pack_out and plan.pack is not None else None
    write_output(text, args.output)
    if pack_text is not None:
        write_output(pack_text, args.pack_out)
    return 0


def _pack_schema(args: argparse.Namespace) -> int:
    from rapid.plan.schema import pack_json_schema

    write_output(json.dumps(pack_json_schema(), indent=2) + "\n", args.output)
    return 0


def _pack_validate(args: argparse.Namespace) -> int:
    from rapid.errors import PlanError
    from rapid.plan.io import load_pack

    try:
        pack = load_pack(args.file)
    except PlanError as exc:
        _print_problems(f"{args.file}: invalid pack description", exc)
        return 1
    n = len(pack.fastener_positions())
    print(
        f"{args.file}: ok: pack '{pack.id}', {pack.outline.length_m} x {pack.outline.width_m} x "
        f"{pack.outline.height_m} m, {len(pack.cover.panels)} panel(s), {n} fastener(s) in "
        f"{len(pack.fasteners)} group(s), {len(pack.steps)} step(s)"
    )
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
