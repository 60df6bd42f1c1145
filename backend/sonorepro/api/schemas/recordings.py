from __future__ import annotations

import uuid
from datetime import datetime
from typing import Any, Literal

from pydantic import Field

from sonorepro.api.schemas.common import InputModel, PublicModel
from sonorepro.store.models import RecordingStatus


class RecordingCreate(InputModel):
    robot: str = Field(default="sim", max_length=64, description="Only 'sim' records live in this server.")
    scenario: Literal["standard", "compression", "forearm"] = "standard"
    seed: int = Field(default=0, ge=0, description="Seeds the simulated sonographer and patient.")


class RecordingDiscard(InputModel):
    reason: str = Field(default="", max_length=2000)


class RecordingPublic(PublicModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    robot: str
    scenario: str
    status: RecordingStatus
    quality: dict[str, Any] | None
    error: str | None
    demonstration_id: uuid.UUID | None
    created_at: datetime
    stopped_at: datetime | None


class RecordingsPublic(PublicModel):
    data: list[RecordingPublic]
    count: int
