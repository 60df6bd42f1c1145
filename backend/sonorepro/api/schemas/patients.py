from __future__ import annotations

import uuid
from datetime import date, datetime
from typing import Literal

from pydantic import Field

from sonorepro.api.schemas.common import InputModel, PublicModel

Limb = Literal["left-leg", "right-leg", "left-arm", "right-arm", "phantom"]


class PatientCreate(InputModel):
    code: str = Field(
        min_length=3,
        max_length=64,
        pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{2,63}$",
        description="Pseudonymous code; never a name.",
    )
    bmi: float | None = Field(default=None, gt=5, lt=100)
    limb: Limb | None = None
    name: str | None = Field(default=None, max_length=200, description="Identifying; stored apart, never logged.")
    birth_date: date | None = None
    record_number: str | None = Field(default=None, max_length=64)


class PatientUpdate(InputModel):
    bmi: float | None = Field(default=None, gt=5, lt=100)
    limb: Limb | None = None


class PatientPublic(PublicModel):
    """The pseudonymous record (identifying data is served only by the identity endpoint)."""

    id: uuid.UUID
    code: str
    bmi: float | None
    limb: str | None
    created_at: datetime


class PatientsPublic(PublicModel):
    data: list[PatientPublic]
    count: int


class PatientIdentityPublic(PublicModel):
    name: str | None
    birth_date: date | None
    record_number: str | None


class ExamSessionCreate(InputModel):
    notes: str = Field(default="", max_length=2000)


class ExamSessionPublic(PublicModel):
    id: uuid.UUID
    patient_id: uuid.UUID
    operator_id: uuid.UUID
    notes: str
    started_at: datetime
    closed_at: datetime | None


class ExamSessionsPublic(PublicModel):
    data: list[ExamSessionPublic]
    count: int
