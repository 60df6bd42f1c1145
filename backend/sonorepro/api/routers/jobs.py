from __future__ import annotations

import uuid

from sonorepro.api.deps import Reader, Router, SessionDep, quick_read
from sonorepro.api.schemas.models import JobPublic
from sonorepro.services import models

router = Router(prefix="/jobs", tags=["jobs"])


@router.get("/{job_id}", response_model=JobPublic)
@quick_read
def get_job(job_id: uuid.UUID, user: Reader, db: SessionDep) -> JobPublic:
    """A background job's status and progress (0..1)."""
    return JobPublic.model_validate(models.get_job(db, job_id))
