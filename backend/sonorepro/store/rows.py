"""Reading rows cheaply: one by its primary key with a statement built once per table, a page of a list in one query.

``Session.get`` builds a SELECT and computes its cache key on every call that misses the session's identity map,
which a request's new session always does: that was about 40 % of reading one row on the 2-core server
(0.9 ms against 1.5 ms, measured while the machine was slow). The prebuilt statement's cache key is computed once.
Lists likewise: a list's query is built once with its values as bound parameters (``bindparam``), and its paged
form once per query, where building both on every call cost a fifth of reading a page of 30 patients.
"""

from __future__ import annotations

import functools
import uuid
from collections.abc import Mapping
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


@functools.lru_cache(maxsize=256)
def _paged(query: Select[Any]) -> Select[Any, int]:
    return query.add_columns(func.count().over()).offset(bindparam("page_offset")).limit(bindparam("page_limit"))


@functools.lru_cache(maxsize=256)
def _counted(query: Select[Any]) -> Select[Any]:
    return select(func.count()).select_from(query.order_by(None).subquery())


def page(
    db: Session, query: Select[M], *, offset: int, limit: int, values: Mapping[str, Any] | None = None
) -> tuple[list[M], int]:
    """One page of ``query``'s rows (ordered as it orders them) and how many rows it has in all; ``values`` are its
    bound parameters.

    ``query`` should be built once (a module's constant), with ``bindparam`` for what varies: its paged form is
    kept per query object. One statement: each row carries the total as a window count (``COUNT(*) OVER ()``,
    computed before the limit), where a count and then the page cost two, each costing more to run through the ORM
    than the rows to read. Only a page past the end, which has no row to carry the total, asks for it on its own.
    """
    found = db.execute(_paged(query), {**(values or {}), "page_offset": offset, "page_limit": limit}).all()
    if found:
        return [row[0] for row in found], int(found[0][1])
    if offset == 0:
        return [], 0
    total: int | None = db.scalar(_counted(query), values)
    return [], total or 0


def like_prefix(prefix: str) -> str:
    """A LIKE pattern for values that start with ``prefix`` (its ``%``, ``_`` and ``/`` escaped with ``/``, as
    ``ESCAPE '/'`` expects): for a prebuilt query, where ``startswith(..., autoescape=True)`` needs the value."""
    return prefix.replace("/", "//").replace("%", "/%").replace("_", "/_") + "%"
