"""`rapid sim snapshot -o frame.png`: one rendered RGB-D frame of the pack from a scan view.

The twin builds the world of the plan (default: the Ioniq 5 template) with `--seed`, puts the arm
at a reachable view of the cover (`--view overview`, or `--view scan:K` for the K-th view of
`rapid.twin.scan_poses`), captures a frame with the twin camera and writes the colour PNG and a
depth visualisation PNG (`<output stem>_depth.png` unless `--depth-output`).
"""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(sim_sub: argparse._SubParsersAction) -> None:
    """Add `snapshot` under `rapid sim`."""
    from rapid.cell.cli import add_cell_argument

    p = sim_sub.add_parser(
        "snapshot",
        help="render the pack's cover from a scan view: colour PNG and a depth PNG",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("-o", "--output", required=True, help="colour PNG to write")
    p.add_argument("--depth-output", default=None, help="depth PNG (default: <stem>_depth.png)")
    p.add_argument("--plan", default=None, help="plan JSON (default: the ioniq5 template)")
    p.add_argument("--seed", type=int, default=0, help="world and sensor seed (default: 0)")
    p.add_argument(
        "--view",
        default="overview",
        help="'overview' (a quarter of the cover from 0.7 m) or 'scan:K' (K-th scan view)",
    )
    p.add_argument("--height", type=float, default=None, help="camera height above the cover [m]")
    p.add_argument("--ideal", action="store_true", help="depth without noise, dropouts, ghosts")
    p.add_argument("--no-cover", action="store_true", help="the cover lifted off (the interior)")
    add_cell_argument(p)
    p.set_defaults(handler=_snapshot)


def _parse_view(text: str) -> tuple[str, int]:
    from rapid.errors import ValidationError

    if text == "overview":
        return "overview", 0
    if text.startswith("scan:"):
        try:
            k = int(text[5:])
        except ValueError:
            k = -1
        if k >= 0:
            return "scan", k
    raise ValidationError(f"expected 'overview' or 'scan:K' (K >= 0), got {text!r}", path="--view")


def _snapshot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from rapid.cell.cli import load_cell_arg
    from rapid.errors import ValidationError
    from rapid.twin.camera import TwinCamera
    from rapid.twin.scan import overview_pose, scan_poses
    from rapid.twin.sensor import SensorConfig
    from rapid.twin.viz import depth_to_rgb, save_png
    from rapid.twin.world import World, WorldConfig

    kind, k = _parse_view(args.view)
    spec = load_cell_arg(args)
    if args.plan:
        from rapid.plan import load_plan

        plan = load_plan(args.plan)
    else:
        from rapid.plan.templates import ioniq5

        plan = ioniq5(spec)
    from rapid.plan.pack_cell import cell_for_plan

    spec = cell_for_plan(spec, plan)  # the views follow the pack's outline
    world = World.from_plan(
        spec, plan, seed=args.seed, config=WorldConfig(cover_on=not args.no_cover)
    )
    if kind == "overview":
        pose = overview_pose(spec, **({"height_m": args.height} if args.height else {}))
    else:
        plan_ = scan_poses(spec, **({"height_m": args.height} if args.height else {}))
        if k >= len(plan_):
            raise ValidationError(f"scan has {len(plan_)} views; K = {k} is too large", "--view")
        pose = plan_[k]
    world.set_q(pose.q)  # the arm at the view (a reachable, checked configuration)
    sensor = SensorConfig.ideal() if args.ideal else SensorConfig()
    with TwinCamera(spec, world, sensor=sensor, seed=args.seed) as camera:
        frame, truth = camera.capture_with_truth()
    out = Path(args.output)
    depth_out = (
        Path(args.depth_output) if args.depth_output else out.with_name(f"{out.stem}_depth.png")
    )
    save_png(out, frame.color)
    save_png(depth_out, depth_to_rgb(frame.depth_m))
    valid = frame.depth_m > 0
    visible = truth.view.visible_parts(min_pixels=20)
    p = pose.T_world_camera[:3, 3]
    print(f"colour  {out}  ({frame.color.shape[1]}x{frame.color.shape[0]})")
    print(
        f"depth   {depth_out}  ({100 * valid.mean():.0f}% valid, "
        f"{frame.depth_m[valid].min():.3f}-{frame.depth_m[valid].max():.3f} m)"
    )
    print(
        f"view    {args.view}: camera at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, "
        f"q = [{', '.join(f'{v:.3f}' for v in pose.q)}]"
    )
    print(f"parts   {len(visible)} in view (ground truth), seed {args.seed}")
    return 0
