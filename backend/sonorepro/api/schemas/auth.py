from __future__ import annotations

import uuid
from datetime import datetime

from pydantic import Field

from sonorepro.api.schemas.common import InputModel, PublicModel
from sonorepro.api.schemas.users import UserPublic


class Token(PublicModel):
    access_token: str
    token_type: str = "bearer"


class LoginRequest(InputModel):
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class SessionPublic(PublicModel):
    """A browser session: the cookie is HttpOnly; send ``csrf_token`` as ``X-CSRF-Token`` on every write."""

    user: UserPublic
    csrf_token: str
    expires_at: datetime | None


class ApiTokenCreate(InputModel):
    name: str = Field(min_length=1, max_length=100, description="What the token is for, e.g. 'batch import'.")


class ApiTokenPublic(PublicModel):
    id: uuid.UUID
    name: str
    created_at: datetime
    expires_at: datetime | None
    last_used_at: datetime | None
    revoked_at: datetime | None


class ApiTokenCreated(ApiTokenPublic):
    """Shown once: store ``access_token`` now, the server keeps only its hash."""

    access_token: str


class ApiTokensPublic(PublicModel):
    data: list[ApiTokenPublic]
    count: int
