"""Security headers on every response (OWASP ASVS 14.4); the live 3D view's page gets its own, looser policy."""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

# The UI is served from this origin only; images come as data:/blob: URLs; WebSockets to this origin.
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; script-src 'self'; "
    "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'; object-src 'none'"
)
#: Where the proxied live 3D view (viser's client) is served; it alone gets :data:`LIVE_CONTENT_SECURITY_POLICY`.
LIVE_PREFIX = "/api/v1/live/"
# viser's client is one HTML file whose inline loader (the first hash) unpacks the bundle and starts it (the
# second hash); the bundle compiles WebAssembly and runs code through eval and a blob: worker, and loads its
# fonts and textures from data:/blob: URLs. Only this path needs that; the UI embeds it in a same-origin frame.
LIVE_CONTENT_SECURITY_POLICY = (
    "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; font-src 'self' data:; "
    "script-src 'self' 'sha256-5iRcjB7VnwnYpbUpHa15FmjNIRu22hIQnvWuocHMxJw=' "
    "'sha256-o/BTEGoB4UnTxqb+3RxwUFQZkWXpqUxouHkbDNrAkqE=' 'wasm-unsafe-eval' 'unsafe-eval'; "
    "worker-src 'self' blob:; connect-src 'self' data: blob:; frame-ancestors 'self'; base-uri 'none'; "
    "form-action 'self'; object-src 'none'"
)
_COMMON = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"permissions-policy", b"camera=(), microphone=(), geolocation=()"),
    (b"cross-origin-opener-policy", b"same-origin"),
]
HEADERS = [
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-frame-options", b"DENY"),
    *_COMMON,
]
LIVE_HEADERS = [
    (b"content-security-policy", LIVE_CONTENT_SECURITY_POLICY.encode()),
    (b"x-frame-options", b"SAMEORIGIN"),
    *_COMMON,
]


class SecurityHeadersMiddleware:
    """Adds :data:`HEADERS` to every HTTP response, and ``Cache-Control: no-store`` to API answers (patient data
    must not stay in shared caches)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        is_api = scope["path"].startswith("/api/")
        extra = LIVE_HEADERS if scope["path"].startswith(LIVE_PREFIX) else HEADERS

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", [])) + extra
                if is_api:
                    headers.append((b"cache-control", b"no-store"))
                message["headers"] = headers
            await send(message)

        await self.app(scope, receive, send_with_headers)
