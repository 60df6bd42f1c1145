from __future__ import annotations

import uuid
from datetime import datetime
from typing import Annotated, Any

from pydantic import Field

from sonorepro.api.schemas.common import ForceCurve, InputModel, PublicModel
from sonorepro.store.models import ScanStatus

#: A coordinate in metres; NaN and infinities are refused here, the workspace box by the service.
Metres = Annotated[float, Field(allow_inf_nan=False)]
#: A point (x, y, z) in metres in the robot base frame.
Point3 = tuple[Metres, Metres, Metres]


class ScanCreate(InputModel):
    model_id: uuid.UUID
    robot: str = Field(default="sim", max_length=64)
    controller: str = Field(
        default="kmp",
        pattern=r"^(kmp|constant:[0-9.]+|step:[0-9.]+:[0-9.]+)$",
        description="kmp, constant:N or step:BASE:PEAK",
    )
    sim_patient: str = Field(default="phantom-b", max_length=32, description="Simulated patient preset (robot sim).")
    sim_thrombus: str | None = Field(default=None, pattern=r"^[0-9.]+:[0-9.]+$", description="AT_MM:LENGTH_MM")
    seed: int = 0
    cap_n: float | None = Field(
        default=None, gt=0, description="Largest force target (N), at most the safety cap; default: the safety cap."
    )
    compression_scale: float = Field(
        default=1.0, ge=0.2, le=1.5, description="Compressions this many times as far above the contact level."
    )
    start_m: Point3 | None = Field(
        default=None,
        description="Start point (x, y, z) m, robot base frame. Robot sim: default the preset's scan start; a real "
        "robot needs it (GET /robots/{robot}/pose reads the hand-guided probe).",
    )
    end_m: Point3 | None = Field(
        default=None,
        description="End point (x, y, z) m, robot base frame. Robot sim: default along the vein over the model's "
        "path length; a real robot needs it. The path may be at most 20 % longer than the model's.",
    )
    via_m: list[Point3] = Field(
        default_factory=list, max_length=20, description="Points (x, y, z) m the path passes, in order."
    )


class ScanAbort(InputModel):
    reason: str = Field(default="", max_length=2000)


class ScanPublic(PublicModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    model_id: uuid.UUID
    robot: str
    status: ScanStatus
    progress: float
    safety_events: list[Any]
    metrics: dict[str, Any]
    options: dict[str, Any]
    recording_sha256: str | None
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    aborted_by_id: uuid.UUID | None


class ScansPublic(PublicModel):
    data: list[ScanPublic]
    count: int


class ScanTrace(PublicModel):
    t_s: list[float]
    measured_n: list[float]
    target_n: list[float]
    target_std_n: list[float]
    demonstrated: list[ForceCurve]


class StripFrame(PublicModel):
    t_s: float
    scan: str
    demonstration: str | None


class ScanStrip(PublicModel):
    frames: list[StripFrame]
