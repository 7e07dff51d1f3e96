"""`TwinArm`: the UR16e on its gantry in the twin, a `rapid.devices.Arm`.

It executes joint trajectories on the world (`World.set_q`, which the scene and the camera follow),
after the interface's checks (joint limits, TCP inside the workspace envelope, joint speeds within
`spec.qd_max`; refused with `WorkspaceViolation`, nothing moves). `move_to_joints` builds a
synchronised trapezoidal move within the speed and acceleration limits (scaled by `speed_scale`)
and checks every sample of it the same way; `move_linear` follows a straight TCP line with the
gantry fixed (closed-form IK every 2 mm, branch kept continuous).

The gantry axis. Given a `Gantry` device (e.g. `rapid.devices.gantry.SocketGantry` talking to the
gantry simulator over its TCP protocol), joint 0 goes through it: the arm commands the gantry's
final position at the speed the trajectory needs and reads the encoder back into the world, so the
real protocol path is exercised. Without one, the twin drives joint 0 of the world directly. Either
way `joint_positions()` reads the world.

Force mode (the unscrew routine's "10 N down"): the socket advances along the TCP's +z until it
touches what lies under it (a ray cast in the scene: fastener head, cover, module...), at most
`force_travel_m`, and then follows that contact — when a fastener backs out and rises, the socket
rides up with it — until `stop_force_mode()`. `comply_laterally()` is force mode with the lateral
axes compliant at 0 N (a UR's force-mode selection vector with x and y free): a socket seated on a
hex is pulled over the fastener's axis by the flanks, and the flange follows. The tool's contact
with the pack is where the arm TRULY is (`World.true_tcp`: the cell's own kinematics), while
commands are, as on the real arm, computed with the spec's model. Time: `time_scale = 0` executes motions at once
(tests, benchmarks; `motion_time_s` accumulates the motions' nominal duration); 1.0 is real time.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from rapid.cell.spec import CellSpec
from rapid.devices import limits
from rapid.devices.interfaces import FORCE_MODE_SPEED_M_S, Arm, Gantry, JointTrajectory
from rapid.errors import DeviceError, UnreachableError, WorkspaceViolation
from rapid.kinematics.fk import fk_tcp
from rapid.motion.trapezoid import trapezoid_trajectory
from rapid.twin.world import World

__all__ = ["TwinArm", "trapezoid_trajectory", "SOCKET_FACE_RADIUS_M"]

_SETTLE_MAX_STEP_RAD = 0.2
"""Largest joint step one force-mode settle may take (beyond it the IK jumped branch)."""

SOCKET_FACE_RADIUS_M = 0.005
"""Radius at which the socket's face meets what is under it (the force-mode contact) [m]."""


class TwinArm(Arm):
    """The twin's arm (see the module docstring).

    Args:
        spec: the cell.
        world: the world it moves in (its joint state is the arm's).
        gantry: drive joint 0 through this device (None: drive the world directly).
        scene: the `TwinScene` used for force-mode contact (default: built when first needed).
        time_scale: 0 executes motions at once; 1.0 in real time.
        force_travel_m: how far force mode advances looking for contact [m].
        follower_thread: in force mode a thread keeps the socket on its contact as the world
            changes; False: the owner calls `follow_contact()` (a cell on simulated time).
        seat_sensor: returns the fastener the socket is seated on now (None: none); the twin's
            cell wires it to the engagement model (or later, `attach_seat_sensor`). Without one,
            `comply_laterally` finds nothing holding the socket.
        lateral_clearance_m: the hex's play: lateral compliance ends at a random spot inside it.

    `motion_time_s` sums the nominal durations of every motion executed [s].
    """

    name = "twin arm"
    supports_linear_moves = True
    supports_force_mode = True
    supports_lateral_compliance = True

    def __init__(
        self,
        spec: CellSpec,
        world: World,
        *,
        gantry: Gantry | None = None,
        scene=None,
        time_scale: float = 0.0,
        force_travel_m: float = 0.03,
        follower_thread: bool = True,
        seat_sensor: Callable[[], str | None] | None = None,
        lateral_clearance_m: float = 0.0001,
    ) -> None:
        super().__init__(spec)
        if not time_scale >= 0:
            raise WorkspaceViolation(f"time_scale must be >= 0, got {time_scale}")
        self.world = world
        self.gantry = gantry
        self.time_scale = float(time_scale)
        self.force_travel_m = float(force_travel_m)
        self._scene = scene
        self._owns_gantry = False
        self._stop_event = threading.Event()
        self._motion_lock = threading.RLock()
        self._force_n: float | None = None
        self._force_origin: np.ndarray | None = None
        self._follower: threading.Thread | None = None
        self._followed_version = -1
        self._follower_thread = follower_thread
        self._ik = None
        self._seated_part: Callable[[], str | None] | None = seat_sensor
        self.lateral_clearance_m = float(lateral_clearance_m)

    # ---- lifecycle -----------------------------------------------------------------------------
    def _connect(self) -> None:
        if self.gantry is not None:
            if not self.gantry.is_connected:
                self.gantry.connect()
                self._owns_gantry = True
            self.world.set_gantry(self.gantry.position_m)

    def _disconnect(self) -> None:
        self._end_force_mode()
        if self.gantry is not None and self._owns_gantry:
            self.gantry.disconnect()
            self._owns_gantry = False

    def _stop(self) -> None:
        self._stop_event.set()
        if self.gantry is not None and self.gantry.is_connected:
            self.gantry.stop()

    # ---- state ---------------------------------------------------------------------------------
    def _joint_positions(self) -> np.ndarray:
        return self.world.q

    @property
    def in_force_mode(self) -> bool:
        return self._force_n is not None

    @property
    def force_n(self) -> float:
        """The force-mode push along the TCP's +z now [N] (0 when not in force mode); the twin's
        engagement model reads it."""
        return float(self._force_n or 0.0)

    def attach_seat_sensor(self, seated_part: Callable[[], str | None] | None) -> None:
        """Wire the engagement model's "which fastener is the socket seated on" (see `seat_sensor`)."""
        self._seated_part = seated_part

    # ---- motion --------------------------------------------------------------------------------
    def _move_to_joints(self, q: np.ndarray, speed_scale: float) -> None:
        traj = trapezoid_trajectory(self.spec, self.world.q, q, speed_scale)
        limits.check_trajectory(self.spec, traj.t_s, traj.q)
        self._execute_trajectory(traj)

    def _execute_trajectory(self, trajectory: JointTrajectory) -> None:
        if self.in_force_mode:
            raise DeviceError("arm is in force mode; call stop_force_mode() before moving")
        with self._motion_lock:
            self._run(trajectory)

    def _run(self, trajectory: JointTrajectory) -> None:
        self._stop_event.clear()
        t, q = trajectory.t_s, trajectory.q
        gantry_moves = self.gantry is not None and abs(q[-1, 0] - q[0, 0]) > 1e-6
        if gantry_moves:
            dt = np.diff(t)
            v_need = float(np.max(np.abs(np.diff(q[:, 0])) / dt)) if len(t) > 1 else 0.0
            vmax = self.spec.gantry.max_speed_m_s * self.spec.safety.speed_scale
            v = min(max(v_need, 0.01), vmax)
            self.gantry.move_to(float(q[-1, 0]), speed_m_s=v, wait=False)
        start = time.monotonic()
        for i in range(len(t)):
            if self._stop_event.is_set():
                break
            if self.time_scale > 0:
                wait = start + (t[i] - t[0]) * self.time_scale - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            qi = q[i].copy()
            if self.gantry is not None:
                qi[0] = self.world.q[0] if not gantry_moves else qi[0]
            self.world.set_q(qi)
        if gantry_moves:
            status = self.gantry.wait_until_idle()
            qf = self.world.q
            # the encoder reads to its resolution (1 mm); at the target within it, the carriage is
            # where it was sent (the controller lands on the commanded position)
            reached = abs(status.position_m - q[-1, 0]) <= self.spec.gantry.encoder_resolution_m
            qf[0] = q[-1, 0] if reached else status.position_m
            self.world.set_q(qf)
        self._add_motion_time(trajectory.duration_s)
        if self._stop_event.is_set():
            raise DeviceError("motion stopped before the end of the trajectory")

    def _solver(self):
        if self._ik is None:
            from rapid.kinematics.gantry import GantryIK, IKWeights

            self._ik = GantryIK(
                self.spec, weights=IKWeights(proximity=0.0, area=0.0), gantry_offsets_m=(0.0,)
            )
        return self._ik

    def linear_path(
        self, T_world_tcp: np.ndarray, speed_m_s: float, step_m: float = 0.002
    ) -> JointTrajectory:
        """The joint trajectory of a straight TCP line from here to `T_world_tcp` at
        `speed_m_s` (gantry fixed; orientation interpolated by slerp), slowed down where a joint
        would exceed its speed limit. Raises `UnreachableError` when a waypoint has no solution
        on the arm's branch: a real arm moves continuously, so the IK's nearest candidate that
        is another branch (the current one left the IK's valid set) is a refusal, never a jump."""
        from scipy.spatial.transform import Rotation, Slerp

        q_now = self.world.q
        T0 = fk_tcp(self.spec, q_now)
        T1 = np.asarray(T_world_tcp, dtype=float)
        dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
        ang = float(Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).magnitude())
        n = max(2, int(math.ceil(max(dist / step_m, ang / 0.01))) + 1)
        s = np.linspace(0.0, 1.0, n)
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
        R = slerp(s).as_matrix()
        qs = np.empty((n, 7))
        qs[0] = q_now
        ik = self._solver()
        for i in range(1, n):
            T = np.eye(4)
            T[:3, :3] = R[i]
            T[:3, 3] = T0[:3, 3] + s[i] * (T1[:3, 3] - T0[:3, 3])
            result = ik.solve(T, qs[i - 1])
            if not result:
                raise UnreachableError(
                    f"straight line blocked at {100 * s[i]:.0f}% (TCP {T[:3, 3].round(4).tolist()})"
                )
            steps = np.max(np.abs(result.q[:, 1:] - qs[i - 1, 1:]), axis=1)
            k = int(np.argmin(steps))
            if steps[k] > _SETTLE_MAX_STEP_RAD:
                raise UnreachableError(
                    f"straight line leaves the arm's branch at {100 * s[i]:.0f}% (TCP "
                    f"{T[:3, 3].round(4).tolist()}: the nearest solution is {steps[k]:.2f} rad away)"
                )
            qs[i] = result.q[k]
        dt_joint = np.max(np.abs(np.diff(qs, axis=0)) / self.spec.qd_max, axis=1)
        dt_line = (dist / (n - 1)) / speed_m_s if dist > 0 else 0.0
        dt = np.maximum(np.maximum(dt_joint * 1.01, dt_line), 1e-4)
        return JointTrajectory(np.concatenate([[0.0], np.cumsum(dt)]), qs)

    def _move_linear(self, T_world_tcp: np.ndarray, speed_m_s: float) -> None:
        if self.in_force_mode:
            raise DeviceError("arm is in force mode; call stop_force_mode() before moving")
        traj = self.linear_path(T_world_tcp, speed_m_s)
        limits.check_trajectory(self.spec, traj.t_s, traj.q)
        with self._motion_lock:
            self._run(traj)

    # ---- force mode ----------------------------------------------------------------------------
    def scene(self):
        """The `TwinScene` used for contact (built on first use)."""
        if self._scene is None:
            from rapid.twin.scene import SceneOptions, TwinScene

            self._scene = TwinScene(self.spec, self.world, SceneOptions(offscreen_size=(64, 48)))
        return self._scene

    def contact_distance_m(self, back_off_m: float = 0.0) -> float | None:
        """Distance along the TCP's +z from the socket tip (moved back by `back_off_m`) to the
        first surface of the pack (its parts included; the robot excluded) that the socket's face
        meets [m], None if none within 1 m. The face is a ring of `SOCKET_FACE_RADIUS_M`: a deep
        socket passes over a stud and lands on the nut, and a drive recess does not stop it."""
        T = self.world.true_tcp()
        z, x, y = T[:3, 2], T[:3, 0], T[:3, 1]
        origin = T[:3, 3] - back_off_m * z
        scene = self.scene()
        hits = []
        for k in range(8):
            a = k * math.pi / 4
            p = origin + SOCKET_FACE_RADIUS_M * (math.cos(a) * x + math.sin(a) * y)
            d = scene.ray_pack(p, z)
            if d is not None:
                hits.append(d)
        if not hits or min(hits) > 1.0:
            return None
        return min(hits) - back_off_m

    def _start_force_mode(self, force_n: float) -> None:
        if self.in_force_mode:
            self._force_n = force_n
            return
        with self._motion_lock:
            d = self.contact_distance_m()
            travel = self.force_travel_m if d is None else min(max(d, 0.0), self.force_travel_m)
            T = fk_tcp(self.spec, self.world.q)
            self._force_origin = T.copy()
            if travel > 1e-5:
                target = T.copy()
                target[:3, 3] += travel * T[:3, 2]
                traj = self.linear_path(target, FORCE_MODE_SPEED_M_S)
                limits.check_trajectory(self.spec, traj.t_s, traj.q)
                self._run(traj)
            self._force_n = force_n
            self._followed_version = -1
            if self._follower_thread:
                self._follower = threading.Thread(
                    target=self._follow, name="twin-arm-force", daemon=True
                )
                self._follower.start()

    def _follow(self) -> None:
        """Keep the socket on its contact while in force mode (the fastener may rise)."""
        seen = -1
        while self._force_n is not None:
            v = self.world.version
            if v != seen:
                seen = v
                # a failed settle keeps the last pose; stop_force_mode() ends the loop
                with contextlib.suppress(Exception):
                    self._settle()
                seen = self.world.version
            time.sleep(0.005)

    def follow_contact(self) -> None:
        """In force mode, bring the socket onto its contact now if the world changed (what the
        follower thread does on its own); a cell on simulated time calls it after every device
        step, so the pose never depends on when that thread ran."""
        if self._force_n is None or self.world.version == self._followed_version:
            return
        with contextlib.suppress(Exception):  # as the follower: a failed settle keeps the pose
            self._settle()
        self._followed_version = self.world.version

    def _settle(self) -> None:
        with self._motion_lock:
            if self._force_n is None or self._force_origin is None:
                return
            back = 0.03
            d = self.contact_distance_m(back_off_m=back)
            if d is None or abs(d) < 2e-5:
                return
            T = fk_tcp(self.spec, self.world.q)
            origin = self._force_origin
            # stay within the force-mode window: from the start pose to force_travel_m beyond
            along = float(np.dot(T[:3, 3] + d * T[:3, 2] - origin[:3, 3], origin[:3, 2]))
            along = min(max(along, -self.force_travel_m), self.force_travel_m)
            target = T.copy()
            target[:3, 3] = origin[:3, 3] + along * origin[:3, 2]
            q_now = self.world.q
            res = self._solver().solve(target, q_now)
            if not res:
                return
            # a real arm in force mode moves continuously: the candidate on the current branch
            # (the nearest), never another one (where the branch leaves the IK's valid set the
            # socket stays where it is)
            q = res.q[int(np.argmin(np.max(np.abs(res.q[:, 1:] - q_now[1:]), axis=1)))]
            if (
                self.spec.within_limits(q)
                and float(np.max(np.abs(q[1:] - q_now[1:]))) <= _SETTLE_MAX_STEP_RAD
            ):
                self.world.set_q(q)

    def _comply_laterally(self) -> float:
        """Let the arm follow the seated socket sideways (force mode, x and y compliant at 0 N):
        the flange comes over the fastener's axis, to within the hex's clearance
        (`lateral_clearance_m`, a random spot inside it). Returns how far the TCP moved [m] (0:
        nothing holds the socket)."""
        clearance_m = self.lateral_clearance_m
        if self._seated_part is None:
            return 0.0
        pid = self._seated_part()
        if pid is None:
            return 0.0
        with self._motion_lock:
            truth = self.world.ground_truth()
            part = truth.parts.get(pid)
            if part is None or not part.present:
                return 0.0
            z_part = part.T_world_part[:3, 2]
            rng = np.random.default_rng([self.world.seed, self.world.version & 0xFFFFFFFF])
            r, a = clearance_m * math.sqrt(rng.uniform()), rng.uniform(0.0, 2 * math.pi)
            moved = 0.0
            for _ in range(3):  # the error is locally constant: converges in two
                T_true = self.world.true_tcp()
                d = T_true[:3, 3] - part.T_world_part[:3, 3]
                lateral = d - float(np.dot(d, z_part)) * z_part
                ex = np.cross(z_part, [0.0, 0.0, 1.0] if abs(z_part[2]) < 0.9 else [1.0, 0, 0])
                ex /= np.linalg.norm(ex)
                ey = np.cross(z_part, ex)
                shift = -lateral + r * (math.cos(a) * ex + math.sin(a) * ey)
                if float(np.linalg.norm(shift)) < 1e-6:
                    break
                T = fk_tcp(self.spec, self.world.q)
                T[:3, 3] += shift
                q = self._solver().solve(T, self.world.q).best
                if q is None or not self.spec.within_limits(q):
                    break
                self.world.set_q(q)
                if self._force_origin is not None:
                    self._force_origin[:3, 3] += shift
                moved += float(np.linalg.norm(shift))
            return moved

    def _stop_force_mode(self) -> None:
        self._end_force_mode()

    def _end_force_mode(self) -> None:
        self._force_n = None
        self._force_origin = None
        if self._follower is not None:
            self._follower.join(timeout=1.0)
            self._follower = None
