"""Typed dependencies: the server context, a database session, the current user and role guards.

Authentication is a bearer token (``Authorization: Bearer ...``, scripts) or the HttpOnly session cookie (browsers).
Cookie-authenticated writes must carry the session's CSRF token in ``X-CSRF-Token``: a cross-site form can make the
browser send the cookie but cannot read the token.

FastAPI runs every plain ``def`` dependency in a worker thread of its own, a hand-off that costs 0.1 to 0.4 ms on
the 2-core server (more when the thread has gone idle or the machine is busy) and queues behind other requests
under load. So the dependencies that do no I/O are ``async def`` and run on the event loop; only the credential
lookup (a query) goes to a thread, and each endpoint to one more (:class:`Router`).
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass
from typing import Annotated, Any
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, Query, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyCookie, OAuth2PasswordBearer
from sqlalchemy.orm import Session

from sonorepro.services import auth
from sonorepro.services.context import ServerContext
from sonorepro.services.errors import AuthenticationError, PermissionDeniedError, ServiceError
from sonorepro.store.models import ApiToken, Role, TokenKind, User

SESSION_COOKIE = "sonorepro_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

_bearer = OAuth2PasswordBearer(tokenUrl="/api/v1/auth/token", auto_error=False)
_cookie = APIKeyCookie(name=SESSION_COOKIE, auto_error=False)


async def get_context(request: Request) -> ServerContext:
    """The server's parts (built once, in the lifespan)."""
    context: ServerContext = request.app.state.context
    return context


ContextDep = Annotated[ServerContext, Depends(get_context)]


async def get_db(context: ContextDep) -> AsyncIterator[Session]:
    """One session per request; services commit their own writes, anything uncommitted is rolled back.

    Making the session touches no database (it connects at its first query, in the thread of whichever dependency or
    endpoint runs that query), so it is made here on the event loop. Closing it, after the response, returns a held
    connection to the pool, which rolls back. On PostgreSQL that is a round trip, so it runs in a thread; on SQLite
    it is an in-process call (about 0.03 ms with the pool's bookkeeping), cheaper than the hand-off to a thread
    (0.1 to 0.4 ms).
    """
    session = context.sessions()
    try:
        yield session
    finally:
        if session.in_transaction() and context.engine.dialect.name != "sqlite":
            await run_in_threadpool(session.close)
        else:
            session.close()


SessionDep = Annotated[Session, Depends(get_db)]


@dataclass(frozen=True)
class Principal:
    """Who is calling and with which credential."""

    user: User
    token: ApiToken
    via_cookie: bool


def get_principal(
    request: Request,
    db: SessionDep,
    context: ContextDep,
    bearer: Annotated[str | None, Depends(_bearer)],
    cookie: Annotated[str | None, Depends(_cookie)],
) -> Principal:
    if bearer:
        user, token = auth.resolve_token(db, context.signing_key, bearer, kind=TokenKind.API)
        return Principal(user=user, token=token, via_cookie=False)
    if cookie:
        user, token = auth.resolve_token(db, context.signing_key, cookie, kind=TokenKind.SESSION)
        if request.method not in SAFE_METHODS and not auth.csrf_matches(
            context.signing_key, token, request.headers.get(CSRF_HEADER)
        ):
            raise PermissionDeniedError(f"missing or wrong {CSRF_HEADER} header; send the csrf_token from login")
        return Principal(user=user, token=token, via_cookie=True)
    raise AuthenticationError("log in, or send an API token as 'Authorization: Bearer <token>'")


PrincipalDep = Annotated[Principal, Depends(get_principal)]


async def get_current_user(principal: PrincipalDep) -> User:
    """The signed-in user (loaded with the credential: no query here)."""
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


def require_roles(*roles: Role) -> Callable[[User], Coroutine[None, None, User]]:
    """A dependency that lets only users with one of ``roles`` through (403 otherwise)."""
    allowed = {role.value for role in roles}
    names = " or ".join(role.value for role in roles)

    async def guard(user: CurrentUser) -> User:
        if user.role not in allowed:
            raise PermissionDeniedError(f"this needs the role {names}; you are {user.role}")
        return user

    return guard


#: Any signed-in user may read pseudonymous records (admins see session metrics across patients).
Reader = CurrentUser
#: Sonographers and clinicians do the clinical work.
ClinicalUser = Annotated[User, Depends(require_roles(Role.SONOGRAPHER, Role.CLINICIAN))]
#: Only a clinician triggers a robot scan.
Clinician = Annotated[User, Depends(require_roles(Role.CLINICIAN))]
#: Only admins manage users and read the audit trail.
Admin = Annotated[User, Depends(require_roles(Role.ADMIN))]


@dataclass(frozen=True)
class PageParams:
    offset: int
    limit: int


async def get_page(
    offset: Annotated[int, Query(ge=0, le=1_000_000, description="Items to skip.")] = 0,
    limit: Annotated[int, Query(ge=1, le=200, description="Items per page (at most 200).")] = 50,
) -> PageParams:
    """The requested page of a list."""
    return PageParams(offset=offset, limit=limit)


PageDep = Annotated[PageParams, Depends(get_page)]


def _in_one_thread(endpoint: Callable[..., Any]) -> Callable[..., Coroutine[None, None, Any]]:
    @functools.wraps(endpoint)  # FastAPI reads the parameters (the dependencies) through __wrapped__
    async def run(*args: Any, **kwargs: Any) -> Any:
        return await run_in_threadpool(endpoint, *args, **kwargs)

    return run


class Router(APIRouter):
    """The router of every resource: a plain ``def`` endpoint (it queries, so it blocks) runs in one worker thread.

    FastAPI runs a ``def`` endpoint in a worker thread and then hands its answer to another one to check it against
    the response model. Here the endpoint is wrapped in a coroutine that runs it in a worker thread, so FastAPI
    checks the answer on the event loop, where checking an instance of the response model is an ``isinstance``
    test: one hand-off fewer per request. Endpoints build their answer model themselves
    (``PatientPublic.model_validate(row)``, in their thread), so no lazy load can run on the event loop.
    """

    def add_api_route(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        blocking = inspect.isfunction(endpoint) and not (
            inspect.iscoroutinefunction(endpoint) or inspect.isgeneratorfunction(endpoint)
        )
        super().add_api_route(path, _in_one_thread(endpoint) if blocking else endpoint, **kwargs)


#: The roles that may watch live telemetry and the live 3D view (patient images): not admins.
WATCHER_ROLES = frozenset({Role.SONOGRAPHER.value, Role.CLINICIAN.value})


def websocket_watcher(context: ServerContext, websocket: WebSocket, db: Session) -> User | None:
    """The clinical user opening ``websocket``, by bearer token or by session cookie, or None when refused.

    Browsers send cookies on cross-site WebSocket handshakes too, so a cookie is accepted only from our own origin.
    """
    header = websocket.headers.get("authorization", "")
    cookie = websocket.cookies.get(SESSION_COOKIE)
    try:
        if header.lower().startswith("bearer "):
            user, _ = auth.resolve_token(db, context.signing_key, header[7:].strip(), kind=TokenKind.API)
        elif cookie:
            origin = websocket.headers.get("origin")
            if origin is None or urlsplit(origin).netloc != websocket.headers.get("host"):
                return None
            user, _ = auth.resolve_token(db, context.signing_key, cookie, kind=TokenKind.SESSION)
        else:
            return None
    except ServiceError:
        return None
    return user if user.role in WATCHER_ROLES else None
