"""When each credential was last used, written in batches off the request path.

``api_tokens.last_used_at`` tells an admin or a token's owner whether a script's token is still in use before
revoking it. Writing it on every request would make every read a write: on SQLite a read on the event loop could
then wait behind the write lock, and the credential check of a read is not even a query most of the time
(:mod:`sonorepro.services.credentials`). A :class:`TokenUseRecorder` notes uses in memory and writes them every
``every_s`` seconds from a thread of its own, in one statement, and once more when the server stops. The time shown
is therefore at most ``every_s`` behind; a use noted just before a crash is lost, never a token or a check.
"""

from __future__ import annotations

import logging
import threading
import uuid
from datetime import datetime

from sqlalchemy import Engine, and_, bindparam, or_, update

from sonorepro.store.models import ApiToken
from sonorepro.store.types import utcnow

log = logging.getLogger(__name__)

# Run on a connection, not through a session: no session event sees it, so the credential cache (emptied by every
# change to a token made through a session) keeps its checks. A later use never moves the time back.
_RECORD_USE = (
    update(ApiToken)
    .where(
        and_(
            ApiToken.id == bindparam("token_id"),
            or_(ApiToken.last_used_at.is_(None), ApiToken.last_used_at < bindparam("used_at")),
        )
    )
    .values(last_used_at=bindparam("used_at"))
)


class TokenUseRecorder:
    """Notes each token's last use (:meth:`note`, thread-safe and cheap) and writes the latest to
    ``api_tokens.last_used_at`` every ``every_s`` seconds (:meth:`start`), and at :meth:`stop`."""

    def __init__(self, engine: Engine, every_s: float) -> None:
        if every_s <= 0:
            raise ValueError("every_s must be > 0")
        self._engine = engine
        self.every_s = every_s
        self._pending: dict[uuid.UUID, datetime] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def note(self, token_id: uuid.UUID) -> None:
        """The token with id ``token_id`` was used now."""
        used_at = utcnow()
        with self._lock:
            self._pending[token_id] = used_at

    def flush(self) -> int:
        """Write the uses noted since the last flush; returns how many tokens were noted. A failed write puts its
        uses back (unless newer ones came meanwhile) for the next flush."""
        with self._lock:
            pending, self._pending = self._pending, {}
        if not pending:
            return 0
        try:
            with self._engine.begin() as connection:
                connection.execute(
                    _RECORD_USE, [{"token_id": token_id, "used_at": at} for token_id, at in pending.items()]
                )
        except Exception:
            with self._lock:
                self._pending = {**pending, **self._pending}
            raise
        return len(pending)

    def start(self) -> None:
        """Flush every ``every_s`` seconds from a thread of its own until :meth:`stop`."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="sonorepro-token-use", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and write what is still noted. If that write fails, the uses are lost (logged): the
        server still stops, as it must with its database gone."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10.0)
            self._thread = None
        self._flush_logged("at shutdown; those uses are lost")

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self._flush_logged(f"kept for the next try in {self.every_s:.0f} s")

    def _flush_logged(self, consequence: str) -> None:
        try:
            self.flush()
        except Exception:  # the database went away for a moment, or for good at shutdown
            log.exception("could not record when tokens were last used (%s)", consequence)
