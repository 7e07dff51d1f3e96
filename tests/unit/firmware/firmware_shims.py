"""Host (CPython) stand-ins for the MicroPython modules the nut-runner firmware imports.

`machine`, `network` and `utime` are small fakes with the MicroPython signatures the firmware uses;
`usocket` is CPython's real `socket`, so the firmware serves real TCP/UDP on loopback. The fake ADC
reads the current of the simulator's physical motor model, driven by the fake enable / PWM /
direction pins, so the firmware's stall detection sees a physical current profile.
"""

from __future__ import annotations

import socket
import sys
import time
import types
from dataclasses import dataclass, field

from rapid.twin.simulators.motor_model import NutRunnerModel

__all__ = ["Hardware", "install", "FIRMWARE_MODULES"]

FIRMWARE_MODULES = ("nr_config", "nr_board", "nr_protocol", "nr_stream")


@dataclass
class Hardware:
    """The fake board: pin levels, PWM duties, the hardware watchdog's feeds, the motor model."""

    model: NutRunnerModel = field(default_factory=NutRunnerModel)
    pins: dict = field(default_factory=dict)
    pwm_u16: dict = field(default_factory=dict)
    wdt_timeout_ms: int | None = None
    wdt_feeds: list = field(default_factory=list)
    pin_enable: int = 27
    pin_pwm: int = 28
    pin_dir: int = 29
    ccw_level: int = 1
    zero_v: float = 0.33
    v_per_a: float = 0.05
    _t: float = field(default_factory=time.monotonic)

    def motor_on(self) -> bool:
        return self.pins.get(self.pin_enable, 0) == 1 and self.pwm_u16.get(self.pin_pwm, 0) > 0

    def adc_volts(self) -> float:
        now = time.monotonic()
        duty = self.pwm_u16.get(self.pin_pwm, 0) / 65535
        self.model.drive(self.motor_on(), duty, self.pins.get(self.pin_dir, 0) == self.ccw_level)
        self.model.advance(max(now - self._t, 1e-6))
        self._t = now
        return self.zero_v + self.model.sample_a() * self.v_per_a


def _machine(hw: Hardware) -> types.ModuleType:
    m = types.ModuleType("machine")

    class Pin:
        IN, OUT = 0, 1

        def __init__(self, pin_id, mode=-1, value=None):
            self.id = pin_id
            if value is not None:
                hw.pins[pin_id] = int(value)

        def value(self, v=None):
            if v is None:
                return hw.pins.get(self.id, 0)
            hw.pins[self.id] = int(bool(v))
            return None

    class PWM:
        def __init__(self, pin, freq=None, duty_u16=None):
            self.pin = pin
            self._freq = freq or 1000
            hw.pwm_u16.setdefault(pin.id, 0)

        def freq(self, f=None):
            if f is None:
                return self._freq
            self._freq = int(f)
            return None

        def duty_u16(self, d=None):
            if d is None:
                return hw.pwm_u16[self.pin.id]
            if not 0 <= int(d) <= 65535:
                raise ValueError("duty_u16 out of range")
            hw.pwm_u16[self.pin.id] = int(d)
            return None

        def deinit(self):
            hw.pwm_u16[self.pin.id] = 0

    class ADC:
        def __init__(self, pin):
            self.pin = pin

        def read_u16(self):
            return max(0, min(65535, int(hw.adc_volts() / 3.3 * 65535)))

    class SPI:
        def __init__(self, spi_id, baudrate=1_000_000, sck=None, mosi=None, miso=None, **kw):
            self.id = spi_id

    class WDT:
        def __init__(self, id=0, timeout=5000):
            if not 1 <= timeout <= 8388:
                raise ValueError("RP2040 WDT timeout is 1 to 8388 ms")
            hw.wdt_timeout_ms = timeout

        def feed(self):
            hw.wdt_feeds.append(time.monotonic())

    def reset():
        raise SystemExit("machine.reset()")

    m.Pin, m.PWM, m.ADC, m.SPI, m.WDT, m.reset = Pin, PWM, ADC, SPI, WDT, reset
    return m


def _network() -> types.ModuleType:
    n = types.ModuleType("network")

    class WIZNET5K:
        def __init__(self, spi, cs, rst):
            self._active = False
            self._if = ("0.0.0.0", "0.0.0.0", "0.0.0.0", "0.0.0.0")

        def active(self, on=None):
            if on is None:
                return self._active
            self._active = bool(on)
            return None

        def ifconfig(self, cfg=None):
            if cfg is None:
                return self._if
            self._if = (
                ("127.0.0.1", "255.0.0.0", "127.0.0.1", "127.0.0.1") if cfg == "dhcp" else cfg
            )
            return None

        def isconnected(self):
            return self._active

    n.WIZNET5K = WIZNET5K
    return n


def _utime() -> types.ModuleType:
    u = types.ModuleType("utime")
    period_ms, period_us = 1 << 30, 1 << 30
    origin = time.monotonic()

    def ticks_ms():
        return int((time.monotonic() - origin) * 1000) % period_ms

    def ticks_us():
        return int((time.monotonic() - origin) * 1e6) % period_us

    def ticks_diff(a, b):
        d = (a - b) % period_ms
        return d - period_ms if d >= period_ms // 2 else d

    def ticks_add(a, b):
        return (a + b) % period_ms

    def sleep_ms(ms):
        time.sleep(ms / 1000)

    u.ticks_ms, u.ticks_us, u.ticks_diff, u.ticks_add = ticks_ms, ticks_us, ticks_diff, ticks_add
    u.sleep_ms, u.sleep, u.time = sleep_ms, time.sleep, time.time
    return u


def install(monkeypatch, firmware_dir, hw: Hardware | None = None) -> Hardware:
    """Put the shims in `sys.modules` and the firmware on `sys.path` for one test."""
    hw = hw if hw is not None else Hardware()
    monkeypatch.setitem(sys.modules, "machine", _machine(hw))
    monkeypatch.setitem(sys.modules, "network", _network())
    monkeypatch.setitem(sys.modules, "utime", _utime())
    monkeypatch.setitem(sys.modules, "usocket", socket)
    for name in FIRMWARE_MODULES:
        monkeypatch.delitem(sys.modules, name, raising=False)
    monkeypatch.syspath_prepend(str(firmware_dir))
    return hw


def uninstall() -> None:
    for name in FIRMWARE_MODULES:
        sys.modules.pop(name, None)
