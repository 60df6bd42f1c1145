"""Exam sessions: one visit of a patient, grouping the demonstrations recorded together."""

from __future__ import annotations

import uuid

from sqlalchemy import bindparam, select
from sqlalchemy.orm import Session

from sonorepro.services import audit
from sonorepro.services.errors import ConflictError, NotFoundError
from sonorepro.services.patients import get_patient, page_of_patient
from sonorepro.store.models import ExamSession, User
from sonorepro.store.rows import by_id
from sonorepro.store.types import utcnow


def open_session(db: Session, actor: User, patient_id: uuid.UUID, *, notes: str = "") -> ExamSession:
    """Start a new exam session for the patient."""
    session = _new_session(db, actor, patient_id, notes)
    db.commit()
    return session


def _new_session(db: Session, actor: User, patient_id: uuid.UUID, notes: str) -> ExamSession:
    patient = get_patient(db, patient_id)
    session = ExamSession(patient_id=patient.id, operator_id=actor.id, notes=notes)
    db.add(session)
    db.flush()
    audit.record(db, actor, "session.open", "exam_session", session.id, new={"patient": patient.code})
    return session


def get_session(db: Session, session_id: uuid.UUID) -> ExamSession:
    session = by_id(db, ExamSession, session_id)
    if session is None:
        raise NotFoundError(f"no exam session {session_id}")
    return session


def current_session(db: Session, actor: User, patient_id: uuid.UUID) -> ExamSession:
    """The patient's newest open session, or a new one (uncommitted: it commits with the caller's upload)."""
    query = (
        select(ExamSession)
        .where(ExamSession.patient_id == patient_id, ExamSession.closed_at.is_(None))
        .order_by(ExamSession.started_at.desc())
        .limit(1)
    )
    return db.scalar(query) or _new_session(db, actor, patient_id, "")


def close_session(db: Session, actor: User, patient_id: uuid.UUID, session_id: uuid.UUID) -> ExamSession:
    """Close the patient's session ``session_id`` (404 when it is another patient's)."""
    session = get_session(db, session_id)
    if session.patient_id != patient_id:
        raise NotFoundError(f"patient {patient_id} has no session {session_id}")
    if session.closed_at is not None:
        raise ConflictError("this session is already closed")
    session.closed_at = utcnow()
    audit.record(db, actor, "session.close", "exam_session", session.id)
    db.commit()
    return session


_OF_PATIENT = (
    select(ExamSession).where(ExamSession.patient_id == bindparam("patient_id")).order_by(ExamSession.started_at.desc())
)


def list_sessions(db: Session, patient_id: uuid.UUID, *, offset: int, limit: int) -> tuple[list[ExamSession], int]:
    return page_of_patient(db, patient_id, _OF_PATIENT, offset=offset, limit=limit)
