# The board's command protocol and safety logic, free of hardware and sockets (host-testable).
# docs/protocols/nutrunner.md. `motor` needs set(enabled, loosen, duty); times are ms ticks.
import nr_config as cfg


def _is_number(tok):
    if not tok:
        return False
    body = tok[1:] if tok[0] in "+-" else tok
    if body.count(".") > 1 or not body.replace(".", "", 1):
        return False
    return body.replace(".", "", 1).isdigit() and len(body) <= 19


class Controller:
    def __init__(self, motor, ticks_diff):
        self.motor = motor
        self._diff = ticks_diff
        self.enabled = False
        self.direction = "CW"
        self.duty = 0.0
        self.fault = None
        self.wd_ms = cfg.WATCHDOG_DEFAULT_MS
        self.last_rx = 0
        self.stream_port = 0
        self.stream_hz = cfg.STREAM_DEFAULT_HZ
        self.latest_a = 0.0
        self.stall_since = None
        self.stream_changed = False
        self._apply()

    # ---- outputs ----------------------------------------------------------------------------
    def running(self):
        return self.enabled and self.duty > 0 and self.fault is None

    def _apply(self):
        run = self.running()
        self.motor.set(run, self.direction == "CCW", self.duty if run else 0.0)
        if not run:
            self.stall_since = None

    def motor_off(self):
        self.enabled = False
        self.duty = 0.0
        self._apply()

    def trip(self, fault):
        self.fault = fault
        self.motor_off()

    # ---- sessions ---------------------------------------------------------------------------
    def connected(self, now_ms):
        self.motor_off()
        self.last_rx = now_ms
        self.stream_port = 0
        self.wd_ms = cfg.WATCHDOG_DEFAULT_MS

    def disconnected(self):
        self.motor_off()
        self.stream_port = 0
        self.wd_ms = cfg.WATCHDOG_DEFAULT_MS

    # ---- periodic ---------------------------------------------------------------------------
    def check(self, now_ms):
        if self.enabled and self._diff(now_ms, self.last_rx) > self.wd_ms:
            self.trip("WATCHDOG")

    def sample(self, now_ms, amps):
        self.latest_a = amps
        if self.running() and amps >= cfg.STALL_FRACTION * cfg.STALL_CURRENT_A * self.duty:
            if self.stall_since is None:
                self.stall_since = now_ms
            elif self._diff(now_ms, self.stall_since) >= cfg.STALL_TIME_MS:
                self.trip("STALL")
        else:
            self.stall_since = None

    def flags(self):
        return int(self.running()) | (int(self.enabled) << 1) | (int(self.fault is not None) << 2)

    # ---- commands ---------------------------------------------------------------------------
    def handle(self, raw, now_ms):
        """One received line (bytes, no newline) -> the reply line (str, no newline) or None."""
        if raw.endswith(b"\r"):
            raw = raw[:-1]
        for i in range(len(raw)):
            b = raw[i]
            if b < 0x20 or b > 0x7E:
                return "ERR SYNTAX byte 0x%02x at position %d is not printable ASCII" % (b, i)
        words = raw.decode().split()
        if not words:
            return None
        self.last_rx = now_ms
        cmd = words[0].upper()
        args = words[1:]
        spec = _COMMANDS.get(cmd)
        if spec is None:
            return "ERR UNKNOWN command %r (try PING, STATUS, DUTY)" % cmd[:20]
        lo, hi, name = spec
        if not lo <= len(args) <= hi:
            want = str(lo) if lo == hi else "%d to %d" % (lo, hi)
            return "ERR SYNTAX %s takes %s argument(s), got %d" % (cmd, want, len(args))
        return getattr(self, name)(args, now_ms)

    def _ping(self, args, now):
        return "OK PING"

    def _id(self, args, now):
        return "OK ID model=rapid-nutrunner fw=%s proto=%s" % (cfg.FW_VERSION, cfg.PROTOCOL)

    def _enable(self, args, now):
        if args[0] not in ("0", "1"):
            return "ERR SYNTAX ENABLE takes 0 or 1, got %r" % args[0][:20]
        on = args[0] == "1"
        if on and self.fault:
            return "ERR FAULT %s latched; send RESET" % self.fault
        self.enabled = on
        self._apply()
        return "OK ENABLE %d" % int(on)

    def _dir(self, args, now):
        d = args[0].upper()
        if d not in ("CW", "CCW"):
            return "ERR SYNTAX DIR takes CW or CCW, got %r" % args[0][:20]
        if d != self.direction and self.running():
            return "ERR BUSY running %s; STOP before reversing" % self.direction
        self.direction = d
        self._apply()
        return "OK DIR %s" % d

    def _duty(self, args, now):
        if not _is_number(args[0]):
            return "ERR SYNTAX duty %r is not a decimal number" % args[0][:20]
        d = float(args[0])
        if not 0.0 <= d <= 1.0:
            return "ERR RANGE duty %s is outside [0, 1]" % args[0][:20]
        self.duty = round(d, 3)
        self._apply()
        return "OK DUTY %.3f" % self.duty

    def _stop(self, args, now):
        self.motor_off()
        return "OK STOP"

    def _status(self, args, now):
        return "OK STATUS en=%d dir=%s duty=%.3f run=%d i=%.3f fault=%s wd=%d t=%d" % (
            int(self.enabled),
            self.direction,
            self.duty,
            int(self.running()),
            self.latest_a,
            self.fault or "NONE",
            self.wd_ms,
            now,
        )

    def _watchdog(self, args, now):
        if not args[0].isdigit():
            return "ERR SYNTAX WATCHDOG takes milliseconds, got %r" % args[0][:20]
        ms = int(args[0])
        if not cfg.WATCHDOG_MIN_MS <= ms <= cfg.WATCHDOG_MAX_MS:
            return "ERR RANGE watchdog %d ms is outside [%d, %d] ms" % (
                ms,
                cfg.WATCHDOG_MIN_MS,
                cfg.WATCHDOG_MAX_MS,
            )
        self.wd_ms = ms
        return "OK WATCHDOG %d" % ms

    def _stream(self, args, now):
        for a in args:
            if not a.isdigit():
                return "ERR SYNTAX STREAM takes a port and an optional rate in Hz"
        port = int(args[0])
        hz = int(args[1]) if len(args) > 1 else cfg.STREAM_DEFAULT_HZ
        if port > 65535:
            return "ERR RANGE port %d is outside [0, 65535]" % port
        if not cfg.STREAM_MIN_HZ <= hz <= cfg.STREAM_MAX_HZ:
            return "ERR RANGE rate %d Hz is outside [%d, %d] Hz" % (
                hz,
                cfg.STREAM_MIN_HZ,
                cfg.STREAM_MAX_HZ,
            )
        self.stream_port = port
        self.stream_hz = hz
        self.stream_changed = True
        return "OK STREAM %d %d" % (port, hz)

    def _reset(self, args, now):
        self.fault = None
        self.motor_off()
        return "OK RESET"


_COMMANDS = {
    "PING": (0, 0, "_ping"),
    "ID": (0, 0, "_id"),
    "ENABLE": (1, 1, "_enable"),
    "DIR": (1, 1, "_dir"),
    "DUTY": (1, 1, "_duty"),
    "STOP": (0, 0, "_stop"),
    "STATUS": (0, 0, "_status"),
    "WATCHDOG": (1, 1, "_watchdog"),
    "STREAM": (1, 2, "_stream"),
    "RESET": (0, 0, "_reset"),
}
