from __future__ import annotations

from sqlalchemy import text

from sonorepro.api.deps import Router, SessionDep, quick_read
from sonorepro.api.schemas.common import Message

router = Router(tags=["health"])


@router.get("/health", response_model=Message)
@quick_read
def health(db: SessionDep) -> Message:
    """200 once the server can serve (the database answers); no authentication."""
    db.execute(text("SELECT 1"))
    return Message(message="ok")
