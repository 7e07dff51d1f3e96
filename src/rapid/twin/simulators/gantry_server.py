"""The gantry controller simulator: a TCP server speaking docs/protocols/gantry.md on loopback.

    with GantrySimServer(spec, port=0) as sim:      # an ephemeral port
        host, port = sim.address
        ...

Limits (travel, speed, acceleration, encoder resolution) come from `spec.gantry`; out-of-range
commands are refused with `ERR RANGE`, never clamped. Faults come from `sim.faults` (a `FaultPlan`).

Halt on silence (docs/protocols/gantry.md): the connection that commanded the move in progress
must send a line at least every `WATCHDOG` ms; when it falls silent the axis brakes at `amax` and
latches `WATCHDOG`, when it disconnects the axis brakes. `service()` checks it: a thread calls it
every `SERVICE_S` on real time; a simulation on its own clock (`service_thread=False`) calls it
whenever its clock advances.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from rapid.cell.spec import CellSpec
from rapid.twin.simulators.faults import FaultKind, FaultPlan
from rapid.twin.simulators.gantry_model import GantryAxis
from rapid.twin.simulators.line_server import CommandError, Connection, LineServer, parse_number

__all__ = ["GantrySimServer", "DEFAULT_WATCHDOG_MS", "SERVICE_S"]

DEFAULT_WATCHDOG_MS = 500
"""The host-silence timeout until a controller sets its own (`WATCHDOG <ms>`)."""
SERVICE_S = 0.01
"""How often the controller checks its watchdog on real time [s]."""


class GantrySimServer(LineServer):
    """The simulated gantry controller for `spec` on `host:port`."""

    name = "gantry"

    def __init__(
        self,
        spec: CellSpec | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        faults: FaultPlan | None = None,
        position_m: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
        service_thread: bool = True,
    ) -> None:
        super().__init__(host, port, faults)
        self.spec = spec if spec is not None else CellSpec.default()
        g = self.spec.gantry
        self.clock = clock
        self.axis = GantryAxis(
            g.travel_m, g.max_speed_m_s, g.max_accel_m_s2, g.encoder_resolution_m, position_m, clock
        )
        self._lock = threading.Lock()
        self.service_thread = service_thread
        self.watchdog_ms = DEFAULT_WATCHDOG_MS
        self.mover: Connection | None = None
        """The connection that commanded the move in progress (its silence stops the axis)."""
        self._mover_rx = clock()
        self.stops: list[tuple[float, str]] = []
        """(clock time, why) of every stop the controller made on its own: `watchdog`,
        `disconnect` (for tests)."""
        self.commands: deque[str] = deque(maxlen=100_000)
        """The command words received, in order, the latest 100,000 (tests: the wire was used)."""

    # ---- ground truth for tests and the twin ---------------------------------------------------
    @property
    def true_position_m(self) -> float:
        """The carriage's true position [m] (not quantised, not frozen by an encoder fault)."""
        with self._lock:
            self.axis.advance()
            return self.axis.p

    # ---- halt on silence -----------------------------------------------------------------------
    def start(self):
        super().start()
        if self.service_thread:
            self._spawn(self._service_loop, "gantry-service")
        return self

    def _service_loop(self) -> None:
        while not self._stop.wait(SERVICE_S):
            self.service()

    def service(self) -> None:
        """Bring the axis to now and stop it if the controller that moves it fell silent."""
        with self._lock:
            self.axis.advance()
            if self.mover is None:
                return
            if not self.axis.moving:
                self.mover = None
                return
            now = self.clock()
            if (now - self._mover_rx) * 1000.0 > self.watchdog_ms:
                self.axis.stop(latch="WATCHDOG")
                self.stops.append((now, "watchdog"))
                self.mover = None

    def on_disconnect(self, conn: Connection) -> None:
        with self._lock:
            if conn is self.mover:
                self.axis.stop()
                self.stops.append((self.clock(), "disconnect"))
                self.mover = None

    # ---- protocol ------------------------------------------------------------------------------
    def handle(self, conn: Connection, words: list[str]) -> str:
        cmd, args = words[0], words[1:]
        with self._lock:
            self.commands.append(cmd)
            if conn is self.mover:
                self._mover_rx = self.clock()
        handler = _COMMANDS.get(cmd)
        if handler is None:
            raise CommandError("UNKNOWN", f"command {cmd[:20]!r} (try PING, STATUS, MOVE)")
        nargs = _NARGS[cmd]
        if not nargs[0] <= len(args) <= nargs[1]:
            want = str(nargs[0]) if nargs[0] == nargs[1] else f"{nargs[0]} to {nargs[1]}"
            raise CommandError("SYNTAX", f"{cmd} takes {want} argument(s), got {len(args)}")
        with self._lock:
            self.axis.advance()
            reply = handler(self, args)
            if cmd in ("MOVE", "HOME") and self.axis.moving:
                self.mover, self._mover_rx = conn, self.clock()
            self._physical_faults(cmd)
            return reply

    def _physical_faults(self, cmd: str) -> None:
        ax = self.axis
        motion = cmd in ("MOVE", "HOME")
        if (motion or ax.moving) and ax.fault is None:
            # the move in progress (any command while it runs) or the one just commanded
            stall = self.faults.take((FaultKind.STALL,), cmd)
            if stall is not None:
                ax.stall_after_m = max(stall.after_m, 1e-6)
            jump = self.faults.take((FaultKind.JUMP,), cmd)
            if jump is not None:
                ax.jump(jump.jump_m)
        enc = self.faults.take(
            (FaultKind.ENCODER,), cmd, when=lambda f: f.after_m == 0 or motion or ax.moving
        )
        if enc is not None:
            if enc.after_m > 0:
                ax.encoder_after_m = enc.after_m
            else:
                ax._encoder_p = ax.p
                ax.halt("ENCODER")

    def _mm(self, value_m: float) -> str:
        return f"{value_m * 1000.0:.3f}"

    def _speed(self, token: str) -> float:
        v = parse_number(token, "speed") / 1000.0
        if not 0.0 < v <= self.axis.vmax + 1e-12:
            raise CommandError(
                "RANGE",
                f"speed {v * 1000:.3f} mm/s is outside (0, {self.axis.vmax * 1000:.3f}] mm/s",
            )
        return v

    def _require_no_fault(self) -> None:
        if self.axis.fault:
            raise CommandError("FAULT", f"{self.axis.fault} latched; send RESET")

    def _cmd_ping(self, args: list[str]) -> str:
        return "OK PING"

    def _cmd_limits(self, args: list[str]) -> str:
        ax = self.axis
        return (
            f"OK LIMITS travel={self._mm(ax.travel_m)} vmax={self._mm(ax.vmax)} "
            f"amax={self._mm(ax.amax)} res={self._mm(ax.resolution_m)}"
        )

    def _cmd_speed(self, args: list[str]) -> str:
        self.axis.default_speed = self._speed(args[0])
        return f"OK SPEED {self._mm(self.axis.default_speed)}"

    def _cmd_move(self, args: list[str]) -> str:
        target = parse_number(args[0], "position") / 1000.0
        speed = self._speed(args[1]) if len(args) > 1 else None
        if not 0.0 <= target <= self.axis.travel_m + 1e-12:
            raise CommandError(
                "RANGE",
                f"position {target * 1000:.3f} mm is outside the travel "
                f"[0, {self.axis.travel_m * 1000:.3f}] mm",
            )
        self._require_no_fault()
        self.axis.move(target, speed)
        return f"OK MOVE {self._mm(target)}"

    def _cmd_home(self, args: list[str]) -> str:
        self._require_no_fault()
        self.axis.home()
        return "OK HOME"

    def _cmd_stop(self, args: list[str]) -> str:
        self.axis.stop()
        return "OK STOP"

    def _cmd_watchdog(self, args: list[str]) -> str:
        if not args[0].isdigit():
            raise CommandError("SYNTAX", f"WATCHDOG takes milliseconds, got {args[0][:20]!r}")
        ms = int(args[0])
        if not 50 <= ms <= 10000:
            raise CommandError("RANGE", f"watchdog {ms} ms is outside [50, 10000] ms")
        self.watchdog_ms = ms
        return f"OK WATCHDOG {ms}"

    def _cmd_reset(self, args: list[str]) -> str:
        self.axis.reset()
        return "OK RESET"

    def _cmd_status(self, args: list[str]) -> str:
        ax = self.axis
        target = "-" if ax.target is None else self._mm(ax.target)
        return (
            f"OK STATUS pos={self._mm(ax.encoder_m())} target={target} vel={self._mm(ax.v)} "
            f"moving={int(ax.moving)} homed={int(ax.homed)} fault={ax.fault or 'NONE'}"
        )


_COMMANDS: dict[str, Callable[[GantrySimServer, list[str]], str]] = {
    "PING": GantrySimServer._cmd_ping,
    "LIMITS": GantrySimServer._cmd_limits,
    "SPEED": GantrySimServer._cmd_speed,
    "MOVE": GantrySimServer._cmd_move,
    "HOME": GantrySimServer._cmd_home,
    "STOP": GantrySimServer._cmd_stop,
    "RESET": GantrySimServer._cmd_reset,
    "STATUS": GantrySimServer._cmd_status,
    "WATCHDOG": GantrySimServer._cmd_watchdog,
}
_NARGS = {
    "PING": (0, 0),
    "LIMITS": (0, 0),
    "SPEED": (1, 1),
    "MOVE": (1, 2),
    "HOME": (0, 0),
    "STOP": (0, 0),
    "RESET": (0, 0),
    "STATUS": (0, 0),
    "WATCHDOG": (1, 1),
}
