"""Typed dependencies: the server context, a database session, the current user and role guards.

Authentication is a bearer token (``Authorization: Bearer ...``, scripts) or the HttpOnly session cookie (browsers).
Cookie-authenticated writes must carry the session's CSRF token in ``X-CSRF-Token``: a cross-site form can make the
browser send the cookie but cannot read the token.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Annotated
from urllib.parse import urlsplit

from fastapi import Depends, Query, Request, WebSocket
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


def get_context(request: Request) -> ServerContext:
    context: ServerContext = request.app.state.context
    return context


ContextDep = Annotated[ServerContext, Depends(get_context)]


def get_db(context: ContextDep) -> Iterator[Session]:
    """One session per request; services commit their own writes, anything uncommitted is rolled back."""
    with context.sessions() as session:
        yield session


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


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


def require_roles(*roles: Role) -> Callable[[User], User]:
    """A dependency that lets only users with one of ``roles`` through (403 otherwise)."""
    allowed = {role.value for role in roles}
    names = " or ".join(role.value for role in roles)

    def guard(user: CurrentUser) -> User:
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


def get_page(
    offset: Annotated[int, Query(ge=0, le=1_000_000, description="Items to skip.")] = 0,
    limit: Annotated[int, Query(ge=1, le=200, description="Items per page (at most 200).")] = 50,
) -> PageParams:
    return PageParams(offset=offset, limit=limit)


PageDep = Annotated[PageParams, Depends(get_page)]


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
