"""Reading rows cheaply: one by its primary key with a statement built once per table, a page of a list in one query.

``Session.get`` builds a SELECT and computes its cache key on every call that misses the session's identity map,
which a request's new session always does: that was about 40 % of reading one row on the 2-core server
(0.9 ms against 1.5 ms, measured while the machine was slow). The prebuilt statement's cache key is computed once.
"""

from __future__ import annotations

import functools
import uuid
from typing import Any, TypeVar

from sqlalchemy import Select, bindparam, func, inspect, select
from sqlalchemy.orm import Session

from sonorepro.store.models import Base

M = TypeVar("M", bound=Base)


@functools.cache
def _by_key(model: type[Base]) -> Select[Any]:
    (key,) = inspect(model).primary_key  # every table here has one id column
    return select(model).where(key == bindparam("key"))


def by_id(db: Session, model: type[M], key: uuid.UUID) -> M | None:
    """The ``model`` row with primary key ``key`` (the session's own instance when it has one), or None."""
    row: M | None = db.scalar(_by_key(model), {"key": key})
    return row


def page(db: Session, query: Select[M], *, offset: int, limit: int) -> tuple[list[M], int]:
    """One page of ``query``'s rows (ordered as it orders them) and how many rows it has in all.

    One statement: each row carries the total as a window count (``COUNT(*) OVER ()``, computed before the limit),
    where a count and then the page cost two, each costing more to run through the ORM than the rows to read. Only
    a page past the end, which has no row to carry the total, asks for it on its own.
    """
    found = db.execute(query.add_columns(func.count().over()).offset(offset).limit(limit)).all()
    if found:
        return [row[0] for row in found], int(found[0][1])
    if offset == 0:
        return [], 0
    total: int | None = db.scalar(select(func.count()).select_from(query.order_by(None).subquery()))
    return [], total or 0
