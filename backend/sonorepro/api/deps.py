"""Typed dependencies: the server context, a database session, the current user and role guards.

Authentication is a bearer token (``Authorization: Bearer ...``, scripts) or the HttpOnly session cookie (browsers).
Cookie-authenticated writes must carry the session's CSRF token in ``X-CSRF-Token``: a cross-site form can make the
browser send the cookie but cannot read the token.

One worker thread per request. FastAPI runs every plain ``def`` dependency and endpoint in a worker thread of its
own; each hand-off costs 0.1 to 0.4 ms on the 2-core server and, worse, every thread that queries releases and
retakes the interpreter lock around each SQLite call, so under load the threads of one request queue behind those
of all others. Here every dependency is ``async def`` and does no I/O: the credential is only read from the
request (:class:`PresentedCredential`), and checking it against the database (and the role against the user) is
deferred to the endpoint's own worker thread, where :class:`Router` resolves it before the endpoint runs and
closes the request's session after it (so a request holds a pooled connection only while it holds a thread).
A request whose parameters fail validation still learns first that it is not signed in or not allowed
(:func:`refusal_before_validation`).
"""

from __future__ import annotations

import functools
import inspect
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, Generic, TypeVar
from urllib.parse import urlsplit

from fastapi import APIRouter, Depends, Query, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.openapi.models import OAuth2 as OAuth2Model
from fastapi.openapi.models import OAuthFlowPassword, OAuthFlows
from fastapi.security.base import SecurityBase
from fastapi.security.utils import get_authorization_scheme_param
from sqlalchemy.orm import Session

from sonorepro.services import auth
from sonorepro.services.context import ServerContext
from sonorepro.services.errors import AuthenticationError, PermissionDeniedError, ServiceError
from sonorepro.store.models import ApiToken, Role, TokenKind, User

SESSION_COOKIE = "sonorepro_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


async def get_context(request: Request) -> ServerContext:
    """The server's parts (built once, in the lifespan)."""
    context: ServerContext = request.app.state.context
    return context


ContextDep = Annotated[ServerContext, Depends(get_context)]


async def get_db(request: Request) -> Session:
    """One session per request; services commit their own writes, anything uncommitted is rolled back.

    Making the session touches no database: it connects at its first query, in the endpoint's worker thread, and
    :class:`Router` closes it there when the endpoint returns (or :func:`refusal_before_validation`, when only a
    refusal's check queried). A request refused before either never connected, so there is nothing to close.
    """
    context: ServerContext = request.app.state.context
    return context.sessions()


SessionDep = Annotated[Session, Depends(get_db)]

T = TypeVar("T")


class Deferred(ABC, Generic[T]):
    """A dependency's value that needs a query: :class:`Router` resolves it in the endpoint's worker thread, so the
    endpoint receives what :meth:`resolve` returns."""

    @property
    @abstractmethod
    def session(self) -> Session:
        """The request's session, which :meth:`resolve` queries."""

    @abstractmethod
    def resolve(self) -> T:
        """The value, queried from :attr:`session`."""


@dataclass(frozen=True)
class Principal:
    """Who is calling and with which credential."""

    user: User
    token: ApiToken
    via_cookie: bool


class PresentedCredential(Deferred[Principal]):
    """The bearer token or session cookie a request presented, checked when resolved (once per request: every guard
    of the request shares it). A write checks it against the database; a read may reuse a check of the last
    moments (:class:`~sonorepro.services.credentials.CredentialCache`, emptied by every change to a user or token),
    so a revocation, logout, expiry or deactivation takes effect from the next request on."""

    def __init__(
        self, context: ServerContext, db: Session, token: str, *, via_cookie: bool, read: bool, csrf: str | None
    ) -> None:
        self._context = context
        self._db = db
        self._token = token
        self._via_cookie = via_cookie
        self._read = read  # a safe method (GET, HEAD, OPTIONS)
        self._csrf = csrf  # the X-CSRF-Token header of a cookie's write, None otherwise
        self._principal: Principal | None = None

    @property
    def session(self) -> Session:
        return self._db

    def resolve(self) -> Principal:
        if self._principal is None:
            kind = TokenKind.SESSION if self._via_cookie else TokenKind.API
            check = self._context.credentials.resolve if self._read else auth.resolve_token
            user, token = check(self._db, self._context.signing_key, self._token, kind=kind)
            if (
                self._via_cookie
                and self._csrf is not None
                and not auth.csrf_matches(self._context.signing_key, token, self._csrf)
            ):
                raise PermissionDeniedError(f"missing or wrong {CSRF_HEADER} header; send the csrf_token from login")
            self._principal = Principal(user=user, token=token, via_cookie=self._via_cookie)
        return self._principal


class UserInRole(Deferred[User]):
    """The user behind a credential, refused (403) unless they have one of ``allowed`` (None: any role)."""

    def __init__(self, credential: PresentedCredential, allowed: frozenset[str] | None, names: str) -> None:
        self._credential = credential
        self._allowed = allowed
        self._names = names

    @property
    def session(self) -> Session:
        return self._credential.session

    def resolve(self) -> User:
        user = self._credential.resolve().user
        if self._allowed is not None and user.role not in self._allowed:
            raise PermissionDeniedError(f"this needs the role {self._names}; you are {user.role}")
        return user


def _defer(request: Request, check: Deferred[Any]) -> None:
    # Kept on the request so that a refusal still comes before a validation error (refusal_before_validation).
    request.state.sonorepro_deferred = [*getattr(request.state, "sonorepro_deferred", ()), check]


class CredentialScheme(SecurityBase):
    """How a request signs in: ``Authorization: Bearer <token>`` (scripts) or the session cookie that
    ``POST /auth/login`` sets (the browser UI, whose writes must also carry ``X-CSRF-Token``).

    One dependency reads either and gives the request's :class:`PresentedCredential` (401 at once when there is
    none), to be checked in the endpoint's thread. FastAPI solves every dependency of every request anew; this one
    replaces three (a bearer scheme, a cookie scheme and one combining them), about a tenth of a read's cost. The
    OpenAPI document shows it as the OAuth2 password flow scripts use; its description names the cookie.
    """

    def __init__(self, auth_path: str) -> None:
        self.model = OAuth2Model(
            flows=OAuthFlows(password=OAuthFlowPassword(tokenUrl=f"{auth_path}/token", scopes={})),
            description=f"A bearer token from {auth_path}/token or {auth_path}/tokens; browsers use the "
            f"{SESSION_COOKIE} cookie from {auth_path}/login instead, and send its CSRF token as {CSRF_HEADER} "
            "with every write.",
        )
        self.scheme_name = "OAuth2PasswordBearer"

    async def __call__(self, request: Request, db: SessionDep) -> PresentedCredential:
        context: ServerContext = request.app.state.context
        read = request.method in SAFE_METHODS
        scheme, bearer = get_authorization_scheme_param(request.headers.get("Authorization"))
        cookie = request.cookies.get(SESSION_COOKIE)
        if scheme.lower() == "bearer" and bearer:
            credential = PresentedCredential(context, db, bearer, via_cookie=False, read=read, csrf=None)
        elif cookie:
            csrf = None if read else request.headers.get(CSRF_HEADER, "")
            credential = PresentedCredential(context, db, cookie, via_cookie=True, read=read, csrf=csrf)
        else:
            raise AuthenticationError("log in, or send an API token as 'Authorization: Bearer <token>'")
        _defer(request, credential)
        return credential


get_principal = CredentialScheme(auth_path="/api/v1/auth")


#: The caller's :class:`Principal` (a :class:`PresentedCredential` that :class:`Router` resolves).
PrincipalDep = Annotated[Principal, Depends(get_principal)]
_CredentialDep = Annotated[PresentedCredential, Depends(get_principal)]


def require_roles(*roles: Role) -> Callable[[Request, PresentedCredential], Any]:
    """A dependency that lets only users with one of ``roles`` through (403 otherwise); no roles: any user."""
    allowed = frozenset(role.value for role in roles) or None
    names = " or ".join(role.value for role in roles)

    async def guard(request: Request, credential: _CredentialDep) -> UserInRole:
        check = UserInRole(credential, allowed, names)
        _defer(request, check)
        return check

    return guard


#: The signed-in user, whatever their role.
CurrentUser = Annotated[User, Depends(require_roles())]
#: Any signed-in user may read pseudonymous records (admins see session metrics across patients).
Reader = CurrentUser
#: Sonographers and clinicians do the clinical work.
ClinicalUser = Annotated[User, Depends(require_roles(Role.SONOGRAPHER, Role.CLINICIAN))]
#: Only a clinician triggers a robot scan.
Clinician = Annotated[User, Depends(require_roles(Role.CLINICIAN))]
#: Only admins manage users and read the audit trail.
Admin = Annotated[User, Depends(require_roles(Role.ADMIN))]


async def refusal_before_validation(request: Request) -> None:
    """Raise the 401 or 403 a request has earned before it is told its parameters are wrong.

    FastAPI calls the dependencies before it reports invalid parameters, so the guards have run; their checks were
    only deferred. Only this error path pays the extra hand-off to a thread.
    """
    checks: list[Deferred[Any]] = getattr(request.state, "sonorepro_deferred", [])
    if checks:
        await run_in_threadpool(_resolved_and_released, {str(n): check for n, check in enumerate(checks)})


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


def _resolved(kwargs: dict[str, Any]) -> dict[str, Any]:
    return {name: value.resolve() if isinstance(value, Deferred) else value for name, value in kwargs.items()}


def _sessions(kwargs: dict[str, Any]) -> list[Session]:
    """The sessions an endpoint's arguments use: its own and its deferred checks' (the same one, normally)."""
    found: list[Session] = []
    for value in kwargs.values():
        session = value.session if isinstance(value, Deferred) else value
        if isinstance(session, Session) and all(session is not seen for seen in found):
            found.append(session)
    return found


def _release(kwargs: dict[str, Any]) -> None:
    """Close the sessions of an endpoint's arguments: their pooled connections go back from this thread."""
    for session in _sessions(kwargs):
        session.close()


def _resolved_and_released(kwargs: dict[str, Any]) -> dict[str, Any]:
    """The arguments with their checks resolved, for an ``async def`` endpoint (which must not query): the
    connection the checks used goes back from this thread."""
    try:
        return _resolved(kwargs)
    finally:
        _release(kwargs)


F = TypeVar("F", bound=Callable[..., Any])
_QUICK_READ_MARK = "__sonorepro_quick_read__"


def quick_read(endpoint: F) -> F:
    """Mark an endpoint that only reads a few indexed rows (no file, no computation, no other service): on SQLite
    :class:`Router` runs it on the event loop instead of in a worker thread.

    SQLite runs inside this process and, in WAL mode, a read never waits for a writer, so such a read takes about
    as long as the hand-off to a thread and back would; it holds the interpreter lock for most of that time anyway,
    so a thread would add no parallelism. On this 2-core machine the hand-offs were the larger part of a read's
    cost under load. Against PostgreSQL every query is a network round trip: there it keeps its thread.
    """
    setattr(endpoint, _QUICK_READ_MARK, True)
    return endpoint


def _database_is_in_process(kwargs: dict[str, Any]) -> bool:
    return all(session.get_bind().dialect.name == "sqlite" for session in _sessions(kwargs))  # none: no database


def _blocking_in_one_thread(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    on_loop_when_in_process = getattr(endpoint, _QUICK_READ_MARK, False)

    def call(kwargs: dict[str, Any]) -> Any:
        try:
            return endpoint(**_resolved(kwargs))
        finally:
            _release(kwargs)  # its answer is built

    @functools.wraps(endpoint)  # FastAPI reads the parameters (the dependencies) through __wrapped__
    async def run(**kwargs: Any) -> Any:
        if on_loop_when_in_process and _database_is_in_process(kwargs):
            return call(kwargs)
        return await run_in_threadpool(call, kwargs)

    return run


def _async_with_checks(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    @functools.wraps(endpoint)
    async def run(**kwargs: Any) -> Any:
        if any(isinstance(value, Deferred) for value in kwargs.values()):
            kwargs = await run_in_threadpool(_resolved_and_released, kwargs)
        return await endpoint(**kwargs)

    return run


#: Set on every endpoint a :class:`Router` registered; ``create_app`` refuses a route without it.
ROUTED_MARK = "__sonorepro_routed__"


class Router(APIRouter):
    """The router of every resource. A plain ``def`` endpoint (it queries, so it blocks) runs in one worker thread
    together with the check of its credential and role (:class:`Deferred`); its session is closed there after it.
    A :func:`quick_read` runs on the event loop when the database is SQLite.

    FastAPI runs a ``def`` endpoint in a worker thread and then hands its answer to another one to check it against
    the response model. Here the endpoint is wrapped in a coroutine, so FastAPI checks the answer on the event loop,
    where checking an instance of the response model is an ``isinstance`` test. Endpoints build their answer model
    themselves (``PatientPublic.model_validate(row)``, in their thread), so no lazy load can run on the event loop.
    An ``async def`` endpoint has its checks resolved in one worker thread before it runs.
    """

    def add_api_route(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        if inspect.iscoroutinefunction(endpoint):
            wrapped = _async_with_checks(endpoint)
        elif inspect.isfunction(endpoint) and not inspect.isgeneratorfunction(endpoint):
            wrapped = _blocking_in_one_thread(endpoint)
        else:
            raise TypeError(f"{endpoint!r}: a Router takes plain or async functions as endpoints")
        setattr(wrapped, ROUTED_MARK, True)
        super().add_api_route(path, wrapped, **kwargs)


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
