"""Fixtures for the device integration tests: simulators on ephemeral loopback ports and the real
drivers connected to them, with short timeouts and a fast gantry so the tests stay quick."""

from __future__ import annotations

import pytest

from rapid.cell.spec import CellSpec, DevicesSpec, Endpoint, GantrySpec
from rapid.devices.gantry import SocketGantry
from rapid.devices.nutrunner import SocketNutRunner
from rapid.twin.simulators.gantry_server import GantrySimServer
from rapid.twin.simulators.nutrunner_server import NutRunnerSimServer

TIMEOUT_S = 0.25


@pytest.fixture
def fast_spec() -> CellSpec:
    return CellSpec(
        gantry=GantrySpec(max_speed_m_s=2.0, max_accel_m_s2=20.0),
        devices=DevicesSpec(timeout_s=TIMEOUT_S),
    )


@pytest.fixture
def gantry_sim(fast_spec):
    with GantrySimServer(fast_spec, port=0, position_m=0.5) as sim:
        yield sim


@pytest.fixture
def gantry(fast_spec, gantry_sim):
    host, port = gantry_sim.address
    with SocketGantry(fast_spec, Endpoint(host=host, port=port)) as g:
        yield g


@pytest.fixture
def nr_sim(fast_spec):
    with NutRunnerSimServer(fast_spec, port=0, seed=1) as sim:
        yield sim


@pytest.fixture
def make_nutrunner(fast_spec, nr_sim):
    """A factory of (unconnected) drivers for `nr_sim`; all are disconnected at teardown."""
    made: list[SocketNutRunner] = []

    def make(**kw) -> SocketNutRunner:
        host, port = nr_sim.address
        kw.setdefault("watchdog_s", 0.3)
        nr = SocketNutRunner(fast_spec, Endpoint(host=host, port=port), udp_port=0, **kw)
        made.append(nr)
        return nr

    yield make
    for nr in made:
        nr.disconnect()


@pytest.fixture
def nutrunner(make_nutrunner):
    with make_nutrunner() as nr:
        yield nr
