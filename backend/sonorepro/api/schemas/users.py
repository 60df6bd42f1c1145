from __future__ import annotations

import uuid
from datetime import datetime

from pydantic import Field

from sonorepro.api.schemas.common import InputModel, PublicModel
from sonorepro.store.models import Role


class UserCreate(InputModel):
    username: str = Field(min_length=2, max_length=64)
    password: str = Field(min_length=12, max_length=1024)
    role: Role


class UserUpdate(InputModel):
    role: Role | None = None
    active: bool | None = None
    password: str | None = Field(default=None, min_length=12, max_length=1024)


class UserPublic(PublicModel):
    id: uuid.UUID
    username: str
    role: Role
    active: bool
    created_at: datetime


class UsersPublic(PublicModel):
    data: list[UserPublic]
    count: int
