"""Cell builders: the one place the main job chooses the twin or the real cell.

`build_cell(spec, plan, ...)` reads `spec.devices.mode`:

- `sim`: the digital twin, a fresh pack built from the plan (seeded); the gantry and the
  nut-runner are driven as the twin's cell builder wires them (`rapid.run.twin_cell`).
- `real`: the UR16e through ur_rtde, the gantry and the nut-runner through their socket drivers at
  the endpoints `cell.toml` names, the RealSense; the cell runs on the wall clock.

Either way the result is a connected `rapid.skills.cell.Cell`; failures to reach a device are one
`DeviceError` line naming the device and its endpoint.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from pathlib import Path

from rapid.cell.spec import CellSpec
from rapid.errors import ConfigError, DeviceError
from rapid.plan.models import Plan
from rapid.skills.cell import Cell
from rapid.skills.clock import CellClock

__all__ = ["build_cell", "build_real_cell", "build_twin_cell", "twin_session"]


def build_twin_cell(
    spec: CellSpec, plan: Plan, *, seed: int = 0, removed: Sequence[str] = (), **kwargs
) -> Cell:
    """The twin's cell for `plan` (pack seed `seed`; `removed`: parts already gone)."""
    from rapid.run.twin_cell import build_twin_cell as _build

    return _build(spec, plan, seed=seed, removed=list(removed), **kwargs)


def build_real_cell(spec: CellSpec) -> Cell:
    """The real cell's drivers, connected (`devices.mode = "real"`)."""
    if spec.devices.mode != "real":
        raise ConfigError(
            f"devices.mode = {spec.devices.mode!r}: the real cell needs devices.mode = 'real'"
        )
    from rapid.devices.factory import open_devices

    devices = open_devices(spec)
    connected = []
    try:
        for device, where in (
            (devices.gantry, _endpoint(spec.devices.gantry)),
            (devices.nutrunner, _endpoint(spec.devices.nutrunner)),
            (devices.arm, f"{spec.devices.arm_host} (RTDE)"),
            (devices.camera, f"serial {spec.devices.camera_serial or 'any'}"),
        ):
            if device is None:
                continue
            try:
                device.connect()
            except DeviceError as exc:
                raise DeviceError(f"cannot reach the {device.name} at {where}: {exc}") from None
            except OSError as exc:
                raise DeviceError(f"cannot reach the {device.name} at {where}: {exc}") from None
            connected.append(device)
    except BaseException:
        for device in reversed(connected):
            with contextlib.suppress(Exception):
                device.disconnect()
        raise
    clock = CellClock(simulated=False)
    # the wrist camera serves the region-of-interest views too (the twin renders them smaller)
    return Cell(
        spec=spec,
        arm=devices.arm,
        nutrunner=devices.nutrunner,
        camera=devices.camera,
        roi_camera=devices.camera,
        gantry=devices.gantry,
        clock=clock,
        closers=[devices.gantry.disconnect],
    )


def build_cell(
    spec: CellSpec, plan: Plan, *, seed: int = 0, removed: Sequence[str] = (), **twin_kwargs
) -> Cell:
    """The cell `spec.devices.mode` names: the twin (`sim`) or the hardware (`real`)."""
    if spec.devices.mode == "real":
        return build_real_cell(spec)
    return build_twin_cell(spec, plan, seed=seed, removed=removed, **twin_kwargs)


def _endpoint(ep) -> str:
    return f"{ep.host}:{ep.port}"


def twin_session(
    store_path: str | Path,
    *,
    spec: CellSpec | None = None,
    seed: int = 0,
    plan: Plan | None = None,
    world_config=None,
    operator=None,
    **cell_kw,
):
    """A `CellSession` on a fresh twin pack of seed `seed`, with the store at `store_path` (the
    plan, default the Ioniq 5 template, is imported when the store holds none; the parts it
    records removed are gone from the twin's pack)."""
    from rapid.skills.session import CellSession
    from rapid.store.store import Store

    spec = spec or CellSpec.default()
    store = Store.open(store_path)
    try:
        if not store.plan_ids():
            if plan is None:
                from rapid.plan.templates import ioniq5

                plan = ioniq5(spec)
            store.import_plan(plan, source="template", actor="session")
        plan_now = store.export_plan()
        from rapid.plan.pack_cell import cell_for_plan

        spec = cell_for_plan(spec, plan_now)  # the pack's outline; the cell's placement
        cell_kw.setdefault("removed", [p.id for p in store.parts(state="removed")])
        cell = build_twin_cell(spec, plan_now, seed=seed, world_config=world_config, **cell_kw)
    except BaseException:
        store.close()
        raise
    return CellSession(spec, store, cell, operator=operator, owns_store=True)
