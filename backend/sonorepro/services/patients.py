"""Patients under a pseudonymous code; identifying data stored apart and shown only on request."""

from __future__ import annotations

import re
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import date
from typing import Any

from sqlalchemy import Select, bindparam, select
from sqlalchemy.orm import Session

from sonorepro.services import audit
from sonorepro.services.errors import ConflictError, InvalidInputError, NotFoundError
from sonorepro.store.models import Patient, PatientIdentity, User
from sonorepro.store.rows import M, by_id, like_prefix, page

CODE_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{2,63}$")
LIMBS = ("left-leg", "right-leg", "left-arm", "right-arm", "phantom")


@dataclass(frozen=True)
class IdentityInput:
    """Identifying data; all optional. Never logged, never exported, never in the audit values."""

    name: str | None = None
    birth_date: date | None = None
    record_number: str | None = None


def _check_limb(limb: str | None) -> None:
    if limb is not None and limb not in LIMBS:
        raise InvalidInputError(f"unknown limb {limb!r}; use one of {', '.join(LIMBS)}", field="limb")


def create_patient(
    db: Session,
    actor: User,
    code: str,
    *,
    bmi: float | None = None,
    limb: str | None = None,
    identity: IdentityInput | None = None,
) -> Patient:
    """A new patient. ``code`` is the pseudonym every recording and export carries: no name in it."""
    if not CODE_PATTERN.match(code):
        raise InvalidInputError("use 3 to 64 letters, digits, '.', '_' or '-' for the pseudonymous code", field="code")
    _check_limb(limb)
    if db.scalar(select(Patient.id).where(Patient.code == code)) is not None:
        raise ConflictError(f"a patient with code {code!r} already exists", field="code")
    patient = Patient(code=code, bmi=bmi, limb=limb, created_by_id=actor.id)
    if identity is not None and any(
        v is not None for v in (identity.name, identity.birth_date, identity.record_number)
    ):
        patient.identity = PatientIdentity(
            name=identity.name, birth_date=identity.birth_date, record_number=identity.record_number
        )
    db.add(patient)
    db.flush()
    # The audit names only the pseudonym and whether identifying data exists, never the data itself.
    audit.record(
        db,
        actor,
        "patient.create",
        "patient",
        patient.id,
        new={"code": code, "bmi": bmi, "limb": limb, "identity_recorded": patient.identity is not None},
    )
    db.commit()
    return patient


def get_patient(db: Session, patient_id: uuid.UUID) -> Patient:
    """The patient with this id; raises :class:`NotFoundError`."""
    patient = by_id(db, Patient, patient_id)
    if patient is None:
        raise NotFoundError(f"no patient {patient_id}")
    return patient


def page_of_patient(
    db: Session,
    patient_id: uuid.UUID,
    query: Select[M],
    *,
    offset: int,
    limit: int,
    values: Mapping[str, Any] | None = None,
) -> tuple[list[M], int]:
    """One page of ``query`` (the rows of patient ``patient_id``: it compares with ``bindparam("patient_id")``) and
    their total; ``values`` are its other bound parameters. Raises :class:`NotFoundError` for an unknown patient.
    Every row's patient exists (foreign key), so only an empty list asks for the patient."""
    rows, count = page(db, query, offset=offset, limit=limit, values={"patient_id": patient_id, **(values or {})})
    if count == 0:
        get_patient(db, patient_id)
    return rows, count


_BY_CODE = select(Patient).order_by(Patient.code)
_BY_CODE_FROM_PREFIX = _BY_CODE.where(Patient.code.like(bindparam("pattern"), escape="/"))


def list_patients(db: Session, *, offset: int, limit: int, code_prefix: str | None = None) -> tuple[list[Patient], int]:
    """One page of patients by code (optionally those whose code starts with ``code_prefix``) and how many match."""
    if not code_prefix:
        return page(db, _BY_CODE, offset=offset, limit=limit)
    return page(db, _BY_CODE_FROM_PREFIX, offset=offset, limit=limit, values={"pattern": like_prefix(code_prefix)})


def update_patient(
    db: Session, actor: User, patient_id: uuid.UUID, *, bmi: float | None = None, limb: str | None = None
) -> Patient:
    """Change BMI or examined limb (the code is permanent: recordings carry it)."""
    patient = get_patient(db, patient_id)
    _check_limb(limb)
    old: dict[str, object] = {}
    new: dict[str, object] = {}
    if bmi is not None and bmi != patient.bmi:
        old["bmi"], new["bmi"] = patient.bmi, bmi
        patient.bmi = bmi
    if limb is not None and limb != patient.limb:
        old["limb"], new["limb"] = patient.limb, limb
        patient.limb = limb
    if new:
        audit.record(db, actor, "patient.update", "patient", patient.id, old=old, new=new)
        db.commit()
    return patient


def get_identity(db: Session, actor: User, patient_id: uuid.UUID) -> PatientIdentity | None:
    """The patient's identifying data; reading it is itself audited."""
    patient = get_patient(db, patient_id)
    audit.record(db, actor, "patient.identity.read", "patient", patient.id)
    db.commit()
    return patient.identity
