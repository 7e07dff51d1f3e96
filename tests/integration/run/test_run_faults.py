"""Faults during the main job (docs/protocols/faults.md): each simulator fault, injected at a
seeded random moment while its device moves, on the twin cell's sockets. The job stops the moving
devices and pauses with one message naming the device; nothing moves after the fault (the gantry
controller gets no motion command and coasts no further than its braking distance, the motor
never starts again, the twin arm's joints are never set again); `--resume` ends in the same part
states as the uninterrupted run, with every record of the paused job kept and no part removed
twice. `RAPID_FAULT_SEED` changes the moments (the failing seed is in the assertion message)."""

from __future__ import annotations

import os
import random
import zlib

import pytest

from rapid.run.fault_bench import (
    FAULT_DEVICES,
    FAULT_KINDS,
    FaultTrialConfig,
    fault_trial,
    trial_ok,
)

PARTS = 3  # first, middle and last of step s01: the gantry travels between them (planned motion
# keeps the gantry still within one part; with 1 or 2 there is no gantry motion to fault)
SEED = int(os.environ.get("RAPID_FAULT_SEED", "0"))


@pytest.fixture(scope="module")
def reference() -> dict:
    ref = fault_trial(FaultTrialConfig("none", parts=PARTS))
    assert ref["exit_code"] == 0 and ref["runs"] == ["completed"], ref
    assert ref["active_s"]["gantry"] and ref["active_s"]["nut-runner"], ref
    return ref


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_a_fault_pauses_the_job_and_resume_ends_as_the_uninterrupted_run(kind, reference):
    rng = random.Random(zlib.crc32(kind.encode()) ^ SEED)
    device = rng.choice(FAULT_DEVICES[kind])
    lo, hi = reference["active_s"][device]
    cfg = FaultTrialConfig(kind, device, round(rng.uniform(lo, hi), 3), parts=PARTS)
    r = fault_trial(cfg)
    ok = trial_ok(r, reference)
    why = f"seed {SEED}, {cfg}: {ok}\n{r}"
    assert ok["injected"], why
    assert r["fault"]["device"] == device, why
    assert ok["paused_one_message"], why
    assert r["runs"][0] == "interrupted" and r["runs"][-1] == "completed", why  # paused, resumed
    assert ok["no_motion_after_fault"], why
    assert ok["nothing_lost"] and ok["no_repeated_removal"], why
    assert ok["recovered"], why
