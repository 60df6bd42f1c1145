from __future__ import annotations

from sonorepro.api.deps import Admin, PageDep, Router, SessionDep, quick_read
from sonorepro.api.schemas.audit import AuditEntriesPublic, AuditEntryPublic, AuditVerificationPublic
from sonorepro.services import audit

router = Router(prefix="/audit", tags=["audit"])


@router.get("", response_model=AuditEntriesPublic)
@quick_read
def list_audit(admin: Admin, db: SessionDep, page: PageDep) -> AuditEntriesPublic:
    """The audit trail, newest first."""
    rows, count = audit.list_entries(db, offset=page.offset, limit=page.limit)
    return AuditEntriesPublic(data=[AuditEntryPublic.model_validate(e) for e in rows], count=count)


@router.get("/verify", response_model=AuditVerificationPublic)
def verify_audit(admin: Admin, db: SessionDep) -> AuditVerificationPublic:
    """Recompute the hash chain; names the first entry that was altered, removed or reordered."""
    result = audit.verify_chain(db)
    return AuditVerificationPublic(
        ok=result.ok, checked=result.checked, first_bad_seq=result.first_bad_seq, reason=result.reason
    )
