"""Random lines never crash the firmware's protocol handler and every answer is well formed."""

from __future__ import annotations

from pathlib import Path

import pytest
from firmware_shims import install, uninstall
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

FIRMWARE_DIR = Path(__file__).resolve().parents[3] / "firmware" / "nutrunner"
WORDS = [
    "PING",
    "ID",
    "ENABLE",
    "DIR",
    "DUTY",
    "STOP",
    "STATUS",
    "WATCHDOG",
    "STREAM",
    "RESET",
    "CW",
    "CCW",
    "0",
    "1",
    "0.5",
    "-1",
    "1e3",
    ".",
    "+.5",
    "65536",
    "99999999999999999999",
]


class Motor:
    def set(self, run, loosen, duty):
        assert 0.0 <= duty <= 1.0
        assert run or duty == 0.0


@pytest.fixture
def nr_protocol(monkeypatch):
    install(monkeypatch, FIRMWARE_DIR)
    import nr_protocol

    yield nr_protocol
    uninstall()


@settings(
    max_examples=300,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    lines=st.lists(
        st.one_of(
            st.binary(max_size=64),
            st.lists(st.sampled_from(WORDS), min_size=1, max_size=4).map(
                lambda w: " ".join(w).encode()
            ),
        ),
        max_size=12,
    )
)
def test_random_lines_get_well_formed_answers(nr_protocol, lines):
    ctl = nr_protocol.Controller(Motor(), lambda a, b: a - b)
    ctl.connected(0)
    for k, line in enumerate(lines):
        reply = ctl.handle(line.replace(b"\n", b""), k)
        assert reply is None or reply.startswith(("OK ", "ERR ")), reply
        assert reply is None or reply.isprintable()
        ctl.check(k)
        ctl.sample(k, 0.0)
        assert 0.0 <= ctl.duty <= 1.0
        assert ctl.fault in (None, "WATCHDOG", "STALL")
