"""Append-only, hash-chained audit trail (21 CFR Part 11 spirit: who, when, what, old and new value, reason).

Each entry's hash covers the previous entry's hash and the entry's own canonical JSON, so changing, removing or
reordering any entry breaks every hash after it; :func:`verify_chain` finds the first broken link. The database
refuses UPDATE and DELETE on the table (triggers in the initial migration).
"""

from __future__ import annotations

import hashlib
import json
import uuid
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select, text
from sqlalchemy.orm import Session

from sonorepro.store.models import AuditEntry, User
from sonorepro.store.rows import page
from sonorepro.store.types import utcnow

GENESIS_HASH = "0" * 64
_PG_AUDIT_LOCK = 0x50A0D17  # one advisory lock id serialises writers of the chain on PostgreSQL


def _jsonable(value: Any) -> Any:
    # Round-trip through JSON so the stored value is exactly what was hashed (UUIDs, dates become strings).
    return None if value is None else json.loads(json.dumps(value, default=str, sort_keys=True))


def entry_digest(prev_hash: str, entry: AuditEntry) -> str:
    """The hash of ``entry`` chained to ``prev_hash``: SHA-256 over the previous hash and the canonical entry."""
    body = {
        "seq": entry.seq,
        "at": entry.at.isoformat(timespec="microseconds"),
        "actor_id": None if entry.actor_id is None else str(entry.actor_id),
        "actor_name": entry.actor_name,
        "action": entry.action,
        "object_type": entry.object_type,
        "object_id": entry.object_id,
        "old_value": entry.old_value,
        "new_value": entry.new_value,
        "reason": entry.reason,
    }
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return hashlib.sha256((prev_hash + canonical).encode()).hexdigest()


def record(
    db: Session,
    actor: User | None,
    action: str,
    object_type: str,
    object_id: uuid.UUID | str,
    *,
    old: dict[str, Any] | None = None,
    new: dict[str, Any] | None = None,
    reason: str = "",
) -> AuditEntry:
    """Append one entry in the caller's transaction, so the write and its audit commit or roll back together.

    ``actor`` None means the system itself (a job, start-up recovery).
    """
    db.flush()
    # Two writers must not read the same end of the chain. PostgreSQL: a lock held to the end of the transaction.
    # SQLite: its one write lock, which a write statement takes (and holds to the commit) even when it changes no
    # row; an audited read (an identity shown) has written nothing before this point.
    if db.get_bind().dialect.name == "postgresql":
        db.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": _PG_AUDIT_LOCK})
    else:
        db.execute(text("UPDATE audit_entries SET seq = seq WHERE 0 = 1"))
    last = db.execute(select(AuditEntry.seq, AuditEntry.hash).order_by(AuditEntry.seq.desc()).limit(1)).first()
    seq, prev_hash = (1, GENESIS_HASH) if last is None else (last.seq + 1, last.hash)
    entry = AuditEntry(
        seq=seq,
        at=utcnow(),
        actor_id=None if actor is None else actor.id,
        actor_name="system" if actor is None else actor.username,
        action=action,
        object_type=object_type,
        object_id=str(object_id),
        old_value=_jsonable(old),
        new_value=_jsonable(new),
        reason=reason,
        prev_hash=prev_hash,
    )
    entry.hash = entry_digest(prev_hash, entry)
    db.add(entry)
    db.flush()
    return entry


@dataclass(frozen=True)
class ChainVerification:
    """Result of :func:`verify_chain`: ``ok`` with how many entries were checked, or the first broken one."""

    ok: bool
    checked: int
    first_bad_seq: int | None = None
    reason: str = ""


def verify_chain(db: Session, *, batch: int = 1000) -> ChainVerification:
    """Recompute every hash in order; report the first entry whose link or content does not match."""
    prev_hash = GENESIS_HASH
    expected_seq = 1
    checked = 0
    offset = 0
    while True:
        rows = db.scalars(select(AuditEntry).order_by(AuditEntry.seq).offset(offset).limit(batch)).all()
        if not rows:
            return ChainVerification(ok=True, checked=checked)
        for entry in rows:
            if entry.seq != expected_seq:
                return ChainVerification(False, checked, expected_seq, f"entry {expected_seq} is missing")
            if entry.prev_hash != prev_hash:
                return ChainVerification(False, checked, entry.seq, "does not link to the previous entry")
            if entry_digest(prev_hash, entry) != entry.hash:
                return ChainVerification(False, checked, entry.seq, "content does not match its hash")
            prev_hash = entry.hash
            expected_seq += 1
            checked += 1
        offset += batch


_NEWEST_FIRST = select(AuditEntry).order_by(AuditEntry.seq.desc())


def list_entries(db: Session, *, offset: int, limit: int) -> tuple[list[AuditEntry], int]:
    """A page of entries, newest first, and the total count."""
    return page(db, _NEWEST_FIRST, offset=offset, limit=limit)
