"""The gantry controller simulator: a TCP server speaking docs/protocols/gantry.md on loopback.

    with GantrySimServer(spec, port=0) as sim:      # an ephemeral port
        host, port = sim.address
        ...

Limits (travel, speed, acceleration, encoder resolution) come from `spec.gantry`; out-of-range
commands are refused with `ERR RANGE`, never clamped. Faults come from `sim.faults` (a `FaultPlan`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from rapid.cell.spec import CellSpec
from rapid.twin.simulators.faults import FaultKind, FaultPlan
from rapid.twin.simulators.gantry_model import GantryAxis
from rapid.twin.simulators.line_server import CommandError, Connection, LineServer, parse_number

__all__ = ["GantrySimServer"]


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
    ) -> None:
        super().__init__(host, port, faults)
        self.spec = spec if spec is not None else CellSpec.default()
        g = self.spec.gantry
        self.axis = GantryAxis(
            g.travel_m, g.max_speed_m_s, g.max_accel_m_s2, g.encoder_resolution_m, position_m, clock
        )
        self._lock = threading.Lock()

    # ---- ground truth for tests and the twin ---------------------------------------------------
    @property
    def true_position_m(self) -> float:
        """The carriage's true position [m] (not quantised, not frozen by an encoder fault)."""
        with self._lock:
            self.axis.advance()
            return self.axis.p

    # ---- protocol ------------------------------------------------------------------------------
    def handle(self, conn: Connection, words: list[str]) -> str:
        cmd, args = words[0], words[1:]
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
            self._physical_faults(cmd)
            return reply

    def _physical_faults(self, cmd: str) -> None:
        ax = self.axis
        motion = cmd in ("MOVE", "HOME")
        if motion and ax.fault is None:
            stall = self.faults.take((FaultKind.STALL,), cmd)
            if stall is not None:
                ax.stall_after_m = max(stall.after_m, 1e-6)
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
}
