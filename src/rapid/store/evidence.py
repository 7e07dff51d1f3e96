"""Evidence that a part was removed: a structured record of what sensed it (DESIGN.md, principle 3).

`Store.mark_removed(part_id, evidence)` accepts an `Evidence` (or a dict that validates as one) and
nothing else. Evidence names the sensor and carries at least one measurement: the nut-runner's
current profile (a fastener backed out: breakaway, then free spin) and/or a post-removal check (the
camera no longer sees the part, a probe finds the hole empty). A failed post-check is not evidence
of removal: record the attempt as failed instead.

Units: amperes, seconds; times are Unix time [s].
"""

from __future__ import annotations

import time
from enum import StrEnum
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["SensorKind", "CurrentProfile", "PostCheck", "Evidence"]


class SensorKind(StrEnum):
    NUTRUNNER_CURRENT = "nutrunner_current"  # the tool board's Hall current sensor
    CAMERA = "camera"  # a post-removal image / detection check
    FORCE_TORQUE = "force_torque"  # the arm's wrench sensing
    PROBE = "probe"  # a touch / socket engagement probe


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CurrentProfile(_Model):
    """Summary of the nut-runner's motor current while unscrewing."""

    samples: int = Field(ge=1, description="current samples in the profile")
    duration_s: float = Field(gt=0, allow_inf_nan=False)
    peak_a: float = Field(ge=0, allow_inf_nan=False)
    mean_a: float = Field(ge=0, allow_inf_nan=False)
    final_a: float = Field(ge=0, allow_inf_nan=False, description="mean over the last 10 %")
    breakaway: bool = Field(description="a torque peak then drop: the fastener broke loose")
    free_spin: bool = Field(description="low steady current at the end: the thread disengaged")

    @model_validator(mode="after")
    def _check(self) -> CurrentProfile:
        if self.mean_a > self.peak_a or self.final_a > self.peak_a:
            raise ValueError("mean_a and final_a cannot exceed peak_a")
        return self

    @property
    def indicates_removal(self) -> bool:
        return self.breakaway and self.free_spin


class PostCheck(_Model):
    """A check after the removal attempt."""

    method: SensorKind
    passed: bool = Field(description="the check confirms the part is gone")
    score: float | None = Field(None, ge=0, le=1, allow_inf_nan=False)
    detail: str = Field("", max_length=2000)


class Evidence(_Model):
    """What sensed a removal. `sensor` is the primary source; at least one measurement is given."""

    sensor: SensorKind
    skill: str = Field(min_length=1, max_length=200, description="the skill that gathered it")
    current_profile: CurrentProfile | None = None
    post_check: PostCheck | None = None
    detection_ids: list[int] = Field(default_factory=list, description="store detection rows")
    captured_at: float = Field(default_factory=time.time, gt=0, allow_inf_nan=False)
    notes: str = Field("", max_length=4000)

    @model_validator(mode="after")
    def _check(self) -> Evidence:
        if self.current_profile is None and self.post_check is None:
            raise ValueError("evidence needs a current_profile or a post_check measurement")
        if self.sensor == SensorKind.NUTRUNNER_CURRENT and self.current_profile is None:
            raise ValueError("sensor 'nutrunner_current' needs its current_profile")
        if self.post_check is not None and not self.post_check.passed:
            raise ValueError(
                "post_check.passed is false: the check does not confirm the removal; "
                "record the attempt as failed instead"
            )
        if (
            self.current_profile is not None
            and self.post_check is None
            and not self.current_profile.indicates_removal
        ):
            raise ValueError(
                "the current profile shows no breakaway and free spin, and there is no "
                "post_check: nothing confirms the removal"
            )
        return self

    def summary(self) -> dict[str, Any]:
        return self.model_dump(mode="json")
