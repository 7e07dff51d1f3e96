"""`RunRecorder`: what a run's devices did, on the cell clock, for its MCAP log.

    recorder = RunRecorder.attach(cell)      # cell.arm / .nutrunner / .camera now record
    ...                                       # run the job
    recorder.write_mcap(recording_path(store.path, run_id), store=store, run_id=run_id)

`attach` replaces the cell's devices with the recording decorators of `rapid.logs.devices` (and
`detach` puts the originals back). What is kept, all stamped on the cell clock (`cell.clock`:
simulated time on the twin, wall time on the real cell):

- joint states: every measured `joint_positions()` and every executed trajectory sample (a
  trajectory starts when `execute_trajectory` is called; a linear move lasts distance / speed,
  as the cell accounts for it);
- the nut-runner's commands (run / stop, direction, duty) and every current sample of its stream,
  with the duty in force; samples are pulled from the device at each device call and moved from
  the device's clock to the cell clock (the twin's tool stamps simulated seconds, a real board
  the host's `time.monotonic()`);
- every captured frame (colour as JPEG, the optical frame's pose, the intrinsics);
- clock pairs (wall `time.time()`, cell time) at each call, which place the store's events
  (stamped with wall time) on the cell clock: on the twin an event takes the cell time of the
  last device call before it; on the real cell the clocks differ by a constant.

Thread-safe (one lock); the samples stay in memory until written.
"""

from __future__ import annotations

import io
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rapid.devices.interfaces import Direction, JointTrajectory, NutRunnerStatus, RGBDFrame

if TYPE_CHECKING:
    from rapid.cell.spec import CellSpec
    from rapid.skills.cell import Cell
    from rapid.skills.clock import CellClock
    from rapid.store.store import Store

__all__ = ["RunRecorder", "Recording", "FrameRecord", "recording_path", "JPEG_QUALITY"]

JPEG_QUALITY = 85
"""JPEG quality of recorded colour frames (Pillow's scale)."""


def recording_path(store_path: str | Path, run_id: int) -> Path:
    """Where a run's recorded MCAP lives: `run-<id>.mcap` beside the store's file."""
    return Path(store_path).parent / f"run-{int(run_id)}.mcap"


@dataclass(frozen=True)
class FrameRecord:
    """One captured frame: cell time [s], camera topic, JPEG bytes, size, K (3x3), pose."""

    t_s: float
    topic: str
    jpeg: bytes
    width: int
    height: int
    K: np.ndarray
    T_world_camera: np.ndarray


@dataclass
class Recording:
    """The samples of one recording (cell times [s]); `simulated`: the cell clock's kind;
    `wall0_s` / `cell0_s`: wall and cell time when recording started (the log's time origin)."""

    simulated: bool
    wall0_s: float
    cell0_s: float
    joints_t: list[float] = field(default_factory=list)
    joints_q: list[np.ndarray] = field(default_factory=list)
    current: list[tuple[float, float, int, float, str, bool]] = field(default_factory=list)
    """(t_s, current_a, seq, duty, direction, enabled) per sample."""
    commands: list[tuple[float, str, str, float]] = field(default_factory=list)
    """(t_s, "run" | "stop", direction, duty)."""
    frames: list[FrameRecord] = field(default_factory=list)
    clock: list[tuple[float, float]] = field(default_factory=list)
    """(wall_s, cell_s) pairs, both non-decreasing."""


class RunRecorder:
    """Records a cell's devices (see the module docstring). Build it with `attach(cell)`."""

    def __init__(self, clock: CellClock, spec: CellSpec) -> None:
        self.clock = clock
        self.spec = spec
        self._lock = threading.RLock()
        self.recording = Recording(
            simulated=bool(clock.simulated), wall0_s=time.time(), cell0_s=clock.now()
        )
        self._cell: Cell | None = None
        self._originals: dict[str, Any] = {}
        self._nut = None  # the RecordingNutRunner, for `sync`
        self._dev_last_t: float | None = None  # newest pulled sample, device clock
        self._cell_last_t = -np.inf  # newest current sample, cell clock
        self._duty = 0.0
        self._direction = Direction.loosen().value
        self._enabled = False
        self._clock_pair()

    # ---- attaching ---------------------------------------------------------------------------
    @classmethod
    def attach(cls, cell: Cell) -> RunRecorder:
        """A recorder on `cell`'s clock, with `cell.arm`, `cell.nutrunner`, `cell.camera` (and
        `cell.roi_camera`, when there is one) replaced by recording wrappers."""
        from rapid.logs.devices import RecordingArm, RecordingCamera, RecordingNutRunner

        rec = cls(cell.clock, cell.spec)
        rec._cell = cell
        rec._originals = {
            "arm": cell.arm,
            "nutrunner": cell.nutrunner,
            "camera": cell.camera,
            "roi_camera": cell.roi_camera,
        }
        if isinstance(cell.arm, RecordingArm):
            raise ValueError("this cell's devices are already recorded (attach once)")
        cell.arm = RecordingArm(cell.arm, rec)
        rec._nut = cell.nutrunner = RecordingNutRunner(cell.nutrunner, rec)
        if cell.camera is not None:
            cell.camera = RecordingCamera(cell.camera, rec, topic="camera")
        if cell.roi_camera is not None:
            cell.roi_camera = RecordingCamera(cell.roi_camera, rec, topic="camera_roi")
        rec.sync()
        return rec

    def detach(self) -> None:
        """Put the cell's original devices back (the recording is kept)."""
        if self._cell is None:
            return
        self.sync()
        for name, device in self._originals.items():
            setattr(self._cell, name, device)
        self._cell = None
        self._nut = None

    @property
    def lock(self) -> threading.RLock:
        """Held while the recording changes: a reader on another thread (the console) holds it
        to read the recording consistently."""
        return self._lock

    # ---- what the wrappers report ------------------------------------------------------------
    def now(self) -> float:
        """The cell clock [s]."""
        return self.clock.now()

    def _clock_pair(self, cell_s: float | None = None) -> None:
        wall = time.time()
        cell = self.clock.now() if cell_s is None else cell_s
        pairs = self.recording.clock
        if pairs:
            if cell <= pairs[-1][1]:
                return  # the cell clock stood still: the earlier pair places what came since
            wall = max(wall, pairs[-1][0])
        pairs.append((wall, cell))

    def sync(self) -> None:
        """Pull the nut-runner's new current samples onto the cell clock; note the clocks."""
        with self._lock:
            self._clock_pair()
            nut = self._nut
            if nut is None or not nut.inner.is_connected:
                return
            t, i, seq = nut.pull_new_samples(self._dev_last_t)
            if len(t) == 0:
                return
            self._dev_last_t = float(t[-1])
            # the twin's nut-runner driver stamps its samples on the cell clock already
            # (rapid.run.twin_cell: the board runs on that clock)
            offset = 0.0 if self.clock.simulated else self.clock.now() - time.monotonic()
            cell_t = t + offset
            if cell_t[0] <= self._cell_last_t:  # never earlier than what was recorded
                cell_t = cell_t + (self._cell_last_t - cell_t[0]) + 1e-6
            self._cell_last_t = float(cell_t[-1])
            duty, direction, enabled = self._duty, self._direction, self._enabled
            self.recording.current.extend(
                (float(tc), float(a), int(s), duty, direction, enabled)
                for tc, a, s in zip(cell_t, i, seq, strict=True)
            )

    def current_cleared(self) -> None:
        """The device's buffer was cleared: its next samples may restart its clock."""
        with self._lock:
            self._dev_last_t = None

    def joint_sample(self, t_s: float, q: np.ndarray, *, moved: bool = False) -> None:
        with self._lock:
            q = np.array(q, dtype=float)
            rec = self.recording
            if rec.joints_t:
                if np.array_equal(q, rec.joints_q[-1]):
                    return  # the same state again: it holds until the next sample
                # a change that took no cell time (the twin settles into force mode at once):
                # at least a microsecond later, so the stream's times strictly increase
                t_s = max(t_s, rec.joints_t[-1] + 1e-6)
            rec.joints_t.append(float(t_s))
            rec.joints_q.append(q)
            if moved:
                self._clock_pair(t_s)

    def trajectory(self, t0_s: float, trajectory: JointTrajectory) -> None:
        with self._lock:
            t = np.asarray(trajectory.t_s) - float(trajectory.t_s[0]) + t0_s
            for ti, qi in zip(t, trajectory.q, strict=True):
                self.joint_sample(float(ti), qi)
            self._clock_pair(float(t[-1]))

    def nut_command(self, command: str, direction: Direction | None, duty: float) -> None:
        with self._lock:
            if direction is not None:
                self._direction = Direction(direction).value
            self._duty = float(duty)
            self._enabled = command == "run"
            self.recording.commands.append((self.now(), command, self._direction, self._duty))

    def nut_status(self, status: NutRunnerStatus) -> None:
        """The board's reported state wins over the last command (a stall latch stops it)."""
        with self._lock:
            self._duty = float(status.duty) if status.enabled else 0.0
            self._direction = Direction(status.direction).value
            self._enabled = bool(status.enabled)

    def frame(self, t_s: float, topic: str, frame: RGBDFrame) -> None:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(frame.color).save(buf, format="JPEG", quality=JPEG_QUALITY)
        K = frame.intrinsics
        record = FrameRecord(
            t_s=float(t_s),
            topic=topic,
            jpeg=buf.getvalue(),
            width=int(K.width),
            height=int(K.height),
            K=np.array([[K.fx, 0.0, K.cx], [0.0, K.fy, K.cy], [0.0, 0.0, 1.0]]),
            T_world_camera=np.array(frame.T_world_camera, dtype=float),
        )
        with self._lock:
            self.recording.frames.append(record)

    # ---- output ------------------------------------------------------------------------------
    def write_mcap(
        self,
        path: str | Path,
        *,
        store: Store | None = None,
        run_id: int | None = None,
    ) -> Path:
        """Write the recording (and, with `store` and `run_id`, that run's events and
        detections) as an MCAP file; returns its path. See `rapid.logs.mcap_log`."""
        from rapid.logs.mcap_log import write_run_mcap

        self.sync()
        with self._lock:
            return write_run_mcap(path, self.recording, spec=self.spec, store=store, run_id=run_id)
