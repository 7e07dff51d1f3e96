"""The twin's cell: a seeded pack (`rapid.twin.World`) with the twin's arm, camera, gantry and
nut-runner, the last two on the wire exactly as on the real cell.

The gantry and the nut-runner are the socket drivers (`SocketGantry`, `SocketNutRunner`) talking
to their simulators (`GantrySimServer`, `NutRunnerSimServer`) on 127.0.0.1 ephemeral ports, started
here; the nut-runner's motor turns against the engagement physics (`SocketLoad`) inside its
simulator. Everything runs on the cell's SIMULATED clock: motions execute at once and the clock
adds their planned durations; the simulators' clock (`SimTime`) follows it through
`CellClock.on_advance` (`_DeviceTime.follow`), which runs the boards up to the new time and returns
only once the nut-runner driver has received every sample of the interval (a barrier on the
board's sample count, not a sleep), so what the skills read is deterministic for a seed. The
drivers wait on the cell clock (a gantry poll advances it) and stamp the current samples on it.
Their heartbeats are fed on the same clock (`heartbeat()`, at most a quarter watchdog apart while
a device moves) instead of by real-time threads, and the arm's force-mode follow runs at the same
instants (`TwinArm.follow_contact`): nothing depends on thread timing. This module wires the twin;
the skills only see the devices.
"""

from __future__ import annotations

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.skills.cell import Cell
from rapid.skills.clock import CellClock

__all__ = ["build_twin_cell", "twin_cover_shape", "DEFAULT_TWIN_CONFIG", "ROI_PX", "SimTime"]

ROI_PX = 96
"""Side of the region-of-interest renders used for servoing and post-checks [px]."""


def _default_config():
    from rapid.twin.kinematic_error import ArmErrorConfig
    from rapid.twin.world import WorldConfig

    # A hand-eye calibration good to ~1.5 mm / 0.25 deg per axis (a checkerboard calibration of a
    # wrist camera); the arm's absolute positioning error of an arm driven with the nominal UR16e
    # model (`ArmErrorConfig`'s defaults, chosen in `rapid.twin.kinematic_error`); the rest
    # (registration, placement) are the twin's defaults.
    return WorldConfig(
        hand_eye_sigma_m=0.0015, hand_eye_sigma_rad=0.0045, arm_error=ArmErrorConfig()
    )


DEFAULT_TWIN_CONFIG = None  # built lazily (pydantic import cost): see `_default_config`


_PRIME_S = 0.02


class SimTime:
    """The device simulators' clock: set by the cell clock's follower, read by the simulators."""

    def __init__(self, t: float = 0.0) -> None:
        self._t = t

    def now(self) -> float:
        return self._t

    def set(self, t: float) -> None:
        self._t = t


class _DeviceTime:
    """Keeps the simulators on the cell clock (see the module docstring)."""

    def __init__(self, time: SimTime, gantry_sim, nut_sim, gantry, nut, arm) -> None:
        self.time = time
        self.arm = arm
        self.gantry_sim, self.nut_sim = gantry_sim, nut_sim
        self.gantry, self.nut = gantry, nut
        self.barrier_timeouts = 0
        """Advances after which the nut-runner's samples did not all arrive (a lost datagram)."""

    def follow(self, t: float) -> None:
        while self.time.now() < t:
            nxt = t
            beat = self.nut_sim.enabled or self.gantry_sim.mover is not None
            if beat:  # the drivers' heartbeats, on this clock: a quarter watchdog apart
                quarter = min(self.nut.watchdog_s, self.gantry.watchdog_s) / 4.0
                nxt = min(t, self.time.now() + quarter)
            self.time.set(nxt)
            self.gantry_sim.service()
            seq = self.nut_sim.service()
            if self.nut.is_connected and not self.nut.wait_for_samples(seq):
                self.barrier_timeouts += 1
            self.arm.follow_contact()  # the socket rides a rising fastener at this instant
            if beat and self.time.now() < t:
                self.nut.heartbeat()
                self.gantry.heartbeat()


def twin_cover_shape(world):
    """The pack model's cover for the collision checks (`rapid.cell.mjcf.CoverShape`) from the
    twin pack's cover geometry: its raised panel and the lower flange the cover fasteners sit
    on (a flat box at the pack's height would hold every seated socket inside it)."""
    from rapid.cell.mjcf import CoverShape

    g = world.cover_geometry
    return CoverShape(
        top_z=float(g.top_z),
        flange_z=float(g.flange_z),
        flange_width_m=float(g.flange_width_m),
        lip_m=float(g.lip_m),
    )


def build_twin_cell(
    spec: CellSpec,
    plan,
    *,
    seed: int = 0,
    world_config=None,
    removed: list[str] | tuple[str, ...] = (),
    engagement=None,
    with_camera: bool = True,
) -> Cell:
    """A connected twin cell for `plan` (pack seed `seed`). `removed`: parts physically gone
    already (a resumed run: the store says so). `engagement`: `EngagementParams` override.
    `cell.extras` holds `world`, `load`, the simulators (`gantry_sim`, `nutrunner_sim`) and the
    drivers (`gantry`); `cell.close()` stops the simulators."""
    from rapid.cell.spec import Endpoint
    from rapid.devices.gantry import SocketGantry
    from rapid.devices.nutrunner import SocketNutRunner
    from rapid.twin.arm import TwinArm
    from rapid.twin.engagement import SocketLoad
    from rapid.twin.simulators.gantry_server import GantrySimServer
    from rapid.twin.simulators.nutrunner_server import NutRunnerSimServer
    from rapid.twin.world import PartState, World

    world = World.from_plan(spec, plan, seed=seed, config=world_config or _default_config())
    for pid in removed:
        if pid in world.part_ids:
            world.set_part_state(pid, PartState.REMOVED)
    clock = CellClock(simulated=True)
    # the boards start one datagram period (20 ms) before the cell clock: catching up to it once
    # connected sends one datagram, so the driver's board-to-host offset is exact before anything
    # reads the stream (a first datagram received late would skew it)
    sim_time = SimTime(clock.now() - _PRIME_S)
    gantry_sim = GantrySimServer(
        spec, port=0, position_m=float(world.q[0]), clock=sim_time.now, service_thread=False
    ).start()
    nut_sim = NutRunnerSimServer(
        spec, port=0, seed=seed, clock=sim_time.now, tick_thread=False
    ).start()
    closers = [nut_sim.close, gantry_sim.close]
    try:
        gantry = SocketGantry(
            spec, Endpoint(port=gantry_sim.address[1]), heartbeat=False, clock=clock
        )
        nut = SocketNutRunner(
            spec, Endpoint(port=nut_sim.address[1]), udp_port=0, keepalive=False, clock=clock
        )
        arm = TwinArm(spec, world, gantry=gantry, time_scale=0.0, follower_thread=False)
        load = SocketLoad(
            spec,
            world,
            tcp_pose=world.true_tcp,
            down_force_n=lambda: arm.force_n,
            params=engagement,
        )
        arm.attach_seat_sensor(
            lambda: (
                load.contact.part_id
                if load.phase == "engaged" and load.contact is not None
                else None
            )
        )
        nut_sim.engage(load)

        def reseat() -> None:  # a new start: the socket looks again at what it sits on
            load.reset()
            nut_sim.model.engage(load)

        nut_sim.on_motor_start = reseat
        # the load is the fastener under a turning socket: between runs the arm lifts and moves
        # the tool, so the engagement state stays as the last run left it (what the arm's seat
        # sensor reads) and the rotor coasts free
        nut_sim.on_motor_stop = nut_sim.model.disengage
        follower = _DeviceTime(sim_time, gantry_sim, nut_sim, gantry, nut, arm)
        clock.on_advance.append(follower.follow)
        cell = Cell(
            spec=spec,
            arm=arm,
            nutrunner=nut,
            gantry=gantry,
            clock=clock,
            closers=closers,
            cover_shape=twin_cover_shape(world),
        )
        cell.extras.update(
            world=world,
            load=load,
            gantry=gantry,
            gantry_sim=gantry_sim,
            nutrunner_sim=nut_sim,
            device_time=follower,
        )
    except BaseException:
        for fn in closers:
            fn()
        raise
    if with_camera:
        from rapid.twin.camera import TwinCamera
        from rapid.twin.scene import SceneOptions, TwinScene

        K = spec.camera.intrinsics
        scene = TwinScene(spec, world, SceneOptions(offscreen_size=(K.width, K.height)))
        cell.camera = TwinCamera(spec, world, seed=seed, scene=scene)
        roi = K.model_copy(
            update=dict(
                width=ROI_PX,
                height=ROI_PX,
                cx=K.cx - (K.width - ROI_PX) / 2,
                cy=K.cy - (K.height - ROI_PX) / 2,
            )
        )
        cell.roi_camera = TwinCamera(spec, world, seed=seed + 7919, scene=scene, intrinsics=roi)
        arm._scene = scene
    try:
        cell.connect()
        if cell.roi_camera is not None:
            cell.roi_camera.connect()
        follower.follow(clock.now())  # the priming datagram (see above); the cell clock stays
        nut.clear_current()
    except BaseException:
        cell.close()
        raise
    _ = np
    return cell
