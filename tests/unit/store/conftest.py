from __future__ import annotations

import pytest

from rapid.plan.templates import ioniq5
from rapid.store import CurrentProfile, Evidence, PostCheck, Store


@pytest.fixture(scope="session")
def ioniq5_plan():
    return ioniq5()


@pytest.fixture()
def store(tmp_path, ioniq5_plan):
    with Store.open(tmp_path / "rapid.sqlite") as s:
        s.import_plan(ioniq5_plan, source="test")
        yield s


@pytest.fixture()
def evidence() -> Evidence:
    return Evidence(
        sensor="nutrunner_current",
        skill="unscrew",
        current_profile=CurrentProfile(
            samples=400,
            duration_s=2.0,
            peak_a=6.5,
            mean_a=2.1,
            final_a=0.6,
            breakaway=True,
            free_spin=True,
        ),
        post_check=PostCheck(method="camera", passed=True, score=0.97, detail="no nut at the pose"),
    )
