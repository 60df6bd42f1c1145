"""Shapes shared by every resource."""

from __future__ import annotations

import uuid

from pydantic import BaseModel, ConfigDict


class PublicModel(BaseModel):
    """A response built from an ORM row."""

    model_config = ConfigDict(from_attributes=True)


class ForceCurve(BaseModel):
    """One demonstration's contact force (N) against time since its contact start (s)."""

    id: uuid.UUID
    t_s: list[float]
    force_n: list[float]


class InputModel(BaseModel):
    """A request body: unknown fields are refused, so a typo is an error rather than silently ignored."""

    model_config = ConfigDict(extra="forbid")


class FieldProblem(BaseModel):
    field: str
    message: str


class Problem(BaseModel):
    """RFC 9457 problem details (``application/problem+json``)."""

    type: str = "about:blank"
    title: str
    status: int
    detail: str
    errors: list[FieldProblem] = []


class Message(BaseModel):
    message: str
