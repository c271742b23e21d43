"""Who may use the dashboard: its own pages, and off loopback only with its token.

Three checks run on every HTTP request and websocket handshake, before viser sees it (so before any
GUI message is sent):

1. **Host** (only when bound to loopback): the ``Host`` header must be a loopback name (``localhost``,
   ``127.x.x.x``, ``[::1]``), the configured host, or the host of an ``--allow-origin``. This stops DNS
   rebinding, where ``evil.example`` is made to resolve to 127.0.0.1 so that its page becomes
   "same-origin" with the dashboard.
2. **Origin** (websockets only): a browser always sends ``Origin`` on a websocket handshake, and a web
   page cannot forge it. It must name this server (the same host and port as the request's ``Host``;
   two loopback names on the same port count as the same server) or be one given with
   ``--allow-origin``. A handshake *without* ``Origin`` does not come from a web page (a script, the
   test suite's protocol client), so it cannot be driven by a hostile site; it is let through this
   check, and still needs the token when there is one.
3. **Token** (when there is one; always off loopback): ``?token=`` in the URL, the cookie the page
   response sets, or ``Authorization: token ...``. viser's client opens its websocket at the page's
   URL *without* the query string, so the token reaches the socket as an HttpOnly, SameSite=Strict
   cookie set on the first page load (one cookie name per port: cookies ignore ports).

The page is also sent with ``frame-ancestors 'none'``: a framed dashboard would pass the Origin check
(its frame's origin is the dashboard's), so a foreign page could make the operator click through it.

:func:`decide` is the pure core; :func:`guard_viser` puts it in front of viser's websocket server.
"""

from __future__ import annotations

import hmac
import http
import inspect
import ipaddress
import logging
import re
import secrets
import socket
import sys
import threading
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, quote, urlsplit

from pipelines.common.errors import HandoverStudioError

log = logging.getLogger("handover_studio.server.access")

TOKEN_ENV = "HANDOVER_STUDIO_TOKEN"
TOKEN_QUERY = "token"
COOKIE_PREFIX = "handover_studio_token_"
TOKEN_RE = re.compile(r"[A-Za-z0-9._~-]{8,256}")  # URL- and cookie-safe as is
WILDCARD_HOSTS = ("", "0.0.0.0", "::")
DEFAULT_PORTS = {"http": 80, "https": 443}
# Sent with every response viser gives: no framing (clickjacking), no token in a Referer.
SECURITY_HEADERS = {
    "Content-Security-Policy": "frame-ancestors 'none'",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
}


class AccessConfigError(HandoverStudioError):
    """A token or an allowed origin that cannot be used; the message names the option."""


class AccessHookError(HandoverStudioError):
    """viser no longer starts its server the way :func:`guard_viser` hooks; serving unguarded is refused."""


# --------------------------------------------------------------------------------------------------
# Names and origins (pure)
# --------------------------------------------------------------------------------------------------


def _bare(host: str) -> str:
    return host.strip().lower().removeprefix("[").removesuffix("]")


def is_loopback_name(host: str) -> bool:
    """``localhost``, ``*.localhost``, ``127.x.x.x`` or ``::1`` (brackets allowed); no DNS lookup."""
    h = _bare(host)
    if h == "localhost" or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def is_loopback_bind(host: str) -> bool:
    """Whether binding ``host`` keeps the dashboard on this machine (a name is resolved)."""
    if host.strip() in WILDCARD_HOSTS:
        return False
    if is_loopback_name(host):
        return True
    try:
        ipaddress.ip_address(_bare(host))
        return False  # an address that is not loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(_bare(host), None)
    except OSError:
        return False  # the bind fails anyway; never assume loopback
    return bool(infos) and all(ipaddress.ip_address(str(i[4][0]).split("%")[0]).is_loopback for i in infos)


def split_host_port(text: str) -> tuple[str, int | None] | None:
    """``("host", port)`` of a ``Host`` header or an origin's netloc (port None when absent); None if malformed."""
    text = text.strip()
    if not text or any(c in text for c in "/@?#\\ "):
        return None
    if text.startswith("["):
        end = text.find("]")
        if end < 0:
            return None
        host, rest = text[1:end], text[end + 1 :]
        try:
            ipaddress.IPv6Address(host.split("%")[0])
        except ValueError:
            return None
    else:
        host, colon, port_text = text.partition(":")
        rest = colon + port_text
        if ":" in port_text:
            return None
    if not host:
        return None
    if not rest:
        return host.lower(), None
    if not rest.startswith(":") or not rest[1:].isdigit() or not 0 < int(rest[1:]) < 65536:
        return None
    return host.lower(), int(rest[1:])


def parse_origin(text: str) -> tuple[str, str, int] | None:
    """``(scheme, host, port)`` of an ``Origin`` (``http://host[:port]``), default port filled in; None if not one."""
    try:
        parts = urlsplit(text.strip())
    except ValueError:
        return None
    scheme = parts.scheme.lower()
    if scheme not in DEFAULT_PORTS or parts.query or parts.fragment or parts.path not in ("", "/"):
        return None
    hp = split_host_port(parts.netloc)
    if hp is None:
        return None
    host, port = hp
    return scheme, host, port if port is not None else DEFAULT_PORTS[scheme]


def _origin_key(scheme: str, host: str, port: int) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"{scheme}://{shown}" + ("" if DEFAULT_PORTS[scheme] == port else f":{port}")


def normalize_origin(text: str) -> str:
    """``text`` as ``scheme://host[:port]`` (lower case, default port dropped); raises on anything else."""
    if text.strip().lower() in ("null", "*"):
        raise AccessConfigError(
            f"--allow-origin {text!r}: give one exact origin such as http://lab-pc:8080 "
            "('null' and '*' would admit pages of any site)"
        )
    parsed = parse_origin(text)
    if parsed is None:
        raise AccessConfigError(
            f"--allow-origin {text!r}: not an origin (expected http[s]://host[:port], no path)"
        )
    return _origin_key(*parsed)


# --------------------------------------------------------------------------------------------------
# Policy and decision (pure)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AccessPolicy:
    """What :func:`decide` enforces. ``token`` None: no token (loopback only)."""

    token: str | None = None
    allowed_origins: frozenset[str] = frozenset()  # normalized, see normalize_origin
    loopback: bool = True  # bound to loopback: the Host header must name this machine
    bind_host: str = "127.0.0.1"

    def cookie_name(self, port: int) -> str:
        return f"{COOKIE_PREFIX}{port}"


@dataclass(frozen=True)
class Decision:
    """``allowed``, else an HTTP ``status`` with a one-line ``reason``; ``set_cookie`` for a page given ``?token=``."""

    allowed: bool
    status: int = 200
    reason: str = ""
    set_cookie: bool = False


def validate_token(token: str, *, source: str = "--token") -> str:
    if not TOKEN_RE.fullmatch(token):
        raise AccessConfigError(
            f"{source}: a token must be 8 to 256 characters from A-Z a-z 0-9 . _ ~ - "
            f"(got {len(token)} character{'s' if len(token) != 1 else ''})"
        )
    return token


def token_from(arg: str | None, environ: Mapping[str, str]) -> tuple[str | None, str]:
    """The token given with ``--token``, else ``$HANDOVER_STUDIO_TOKEN`` (empty counts as unset), and where it came from."""
    if arg is not None:
        return validate_token(arg, source="--token"), "--token"
    env = environ.get(TOKEN_ENV, "")
    if env:
        return validate_token(env, source=f"${TOKEN_ENV}"), f"${TOKEN_ENV}"
    return None, ""


def make_policy(host: str, token: str | None, allowed_origins: Iterable[str] = ()) -> AccessPolicy:
    """The policy for binding ``host``: a token is generated when none is given and ``host`` is not loopback."""
    loopback = is_loopback_bind(host)
    if token is not None:
        validate_token(token, source="token")
    elif not loopback:
        token = secrets.token_urlsafe(24)
    origins = frozenset(normalize_origin(o) for o in allowed_origins)
    return AccessPolicy(token=token, allowed_origins=origins, loopback=loopback, bind_host=host)


def _same_token(expected: str, presented: str) -> bool:
    return hmac.compare_digest(expected.encode("utf-8"), presented.encode("utf-8", "replace"))


def _cookies(values: Iterable[str]) -> Iterator[tuple[str, str]]:
    for header in values:
        for part in header.split(";"):
            name, eq, value = part.strip().partition("=")
            if eq:
                yield name.strip(), value.strip().strip('"')


def _origin_matches(origin: tuple[str, str, int], host_header: str | None) -> bool:
    scheme, o_host, o_port = origin
    hp = split_host_port(host_header or "")
    if hp is None:
        return False
    h_host, h_port = hp
    if o_port != (h_port if h_port is not None else DEFAULT_PORTS[scheme]):
        return False
    if _bare(o_host) == _bare(h_host):
        return True
    # the page and the socket both on this machine's loopback, under two of its names, same port
    return is_loopback_name(o_host) and is_loopback_name(h_host)


def decide(policy: AccessPolicy, path: str, headers: Iterable[tuple[str, str]], local_port: int) -> Decision:
    """Whether a request for ``path`` with ``headers`` (raw name/value pairs) may reach viser."""
    by_name: dict[str, list[str]] = {}
    for name, value in headers:
        by_name.setdefault(name.lower(), []).append(value)

    def one(name: str) -> str | None:
        values = by_name.get(name)
        return values[0] if values else None

    host_header = one("host")
    # any mention counts: the Origin check must not hinge on how websockets parses an odd header
    is_websocket = any(
        t.strip().lower() == "websocket" for v in by_name.get("upgrade", []) for t in v.split(",")
    )
    if policy.loopback:
        hp = split_host_port(host_header or "")
        allowed_hosts = {_bare(policy.bind_host)} | {
            _bare(p[1]) for o in policy.allowed_origins if (p := parse_origin(o)) is not None
        }
        if hp is None or not (is_loopback_name(hp[0]) or _bare(hp[0]) in allowed_hosts):
            return Decision(
                False,
                403,
                f"Host {host_header!r} is not this machine's loopback name "
                "(the dashboard listens on loopback only; open it at localhost)",
            )
    if is_websocket and len(by_name.get("origin", [])) > 1:
        return Decision(False, 403, "more than one Origin header")
    origin = one("origin")
    if is_websocket and origin is not None:
        parsed = parse_origin(origin)
        known = parsed is not None and (
            _origin_key(*parsed) in policy.allowed_origins or _origin_matches(parsed, host_header)
        )
        if not known:
            return Decision(
                False,
                403,
                f"websocket from origin {origin!r} refused: only the dashboard's own pages may "
                "control it (serve --allow-origin ORIGIN admits another)",
            )
    if policy.token is None:
        return Decision(True)
    token = policy.token
    query = parse_qs(urlsplit(path).query).get(TOKEN_QUERY, [])
    by_query = any(_same_token(token, q) for q in query)
    by_cookie = any(
        name == policy.cookie_name(local_port) and _same_token(token, value)
        for name, value in _cookies(by_name.get("cookie", []))
    )
    auth = (one("authorization") or "").strip()
    scheme, _, value = auth.partition(" ")
    by_header = scheme.lower() in ("token", "bearer") and _same_token(token, value.strip())
    if not (by_query or by_cookie or by_header):
        what = "wrong token" if query else "no token"
        return Decision(
            False,
            403,
            f"{what}: this dashboard needs its token; open the URL that `handover-studio serve` "
            "printed (it ends in ?token=...)",
        )
    return Decision(True, set_cookie=by_query and not is_websocket)


def cookie_header(policy: AccessPolicy, port: int) -> str:
    assert policy.token is not None
    return f"{policy.cookie_name(port)}={policy.token}; Path=/; HttpOnly; SameSite=Strict"


# --------------------------------------------------------------------------------------------------
# URLs and addresses
# --------------------------------------------------------------------------------------------------


def url_for(host: str, port: int, token: str | None) -> str:
    """``http://host:port`` (IPv6 in brackets), with ``/?token=`` when there is a token."""
    h = _bare(host)
    shown = f"[{h}]" if ":" in h else h
    base = f"http://{shown}:{port}"
    return f"{base}/?{TOKEN_QUERY}={quote(token, safe='')}" if token else base


def local_host_for(bind_host: str) -> str:
    """The name this machine's own browser uses for a dashboard bound to ``bind_host``."""
    h = bind_host.strip()
    if h in ("", "0.0.0.0"):
        return "127.0.0.1"
    if h == "::":
        return "::1"  # asyncio binds "::" IPv6-only
    if _bare(h) == "127.0.0.1":
        return "localhost"
    return _bare(h)


def network_addresses(bind_host: str) -> list[str]:
    """Names and addresses other machines may reach a wildcard bind at: this host's name, then its IPs.

    No packet is sent: the outbound-interface address comes from ``connect`` on a UDP socket.
    """
    want6 = bind_host.strip() in ("", "::")
    want4 = bind_host.strip() in ("", "0.0.0.0")
    out: list[str] = []

    def add(a: str) -> None:
        a = a.split("%")[0]
        try:
            ip = ipaddress.ip_address(a)
        except ValueError:
            return
        if (
            ip.is_loopback
            or ip.is_link_local
            or (ip.version == 4 and not want4)
            or (ip.version == 6 and not want6)
        ):
            return
        if a not in out:
            out.append(a)

    name = socket.gethostname()
    try:
        for info in socket.getaddrinfo(name, None, proto=socket.IPPROTO_TCP):
            add(str(info[4][0]))
    except OSError:
        pass
    for family, probe in ((socket.AF_INET, "10.255.255.255"), (socket.AF_INET6, "fd00::1")):
        try:
            with socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((probe, 9))
                add(str(s.getsockname()[0]))
        except OSError:
            pass
    return ([name] if name and not is_loopback_name(name) else []) + out


# --------------------------------------------------------------------------------------------------
# The hook into viser
# --------------------------------------------------------------------------------------------------

_HOOK_LOCK = threading.Lock()
_refusals_logged: set[str] = set()


@dataclass
class HookState:
    calls: int = 0  # websockets servers viser started while the hook was in place


def guarded_process_request(policy: AccessPolicy, inner: Callable[..., Any] | None) -> Callable[..., Any]:
    """A websockets ``process_request`` that runs :func:`decide` and then viser's own ``inner``."""
    from websockets.datastructures import Headers
    from websockets.http11 import Response

    def finish(response: Any, decision: Decision, port: int) -> Any:
        if isinstance(response, Response):
            for k, v in SECURITY_HEADERS.items():
                response.headers[k] = v
            if decision.set_cookie:
                response.headers["Set-Cookie"] = cookie_header(policy, port)
                response.headers["Cache-Control"] = "no-store"
        return response

    def process_request(connection: Any, request: Any) -> Any:
        port = int(connection.local_address[1])
        decision = decide(policy, request.path, request.headers.raw_items(), port)
        if not decision.allowed:
            if decision.reason not in _refusals_logged and len(_refusals_logged) < 256:
                _refusals_logged.add(decision.reason)
                peer = connection.remote_address[0] if connection.remote_address else "?"
                log.warning("refused %s from %s: %s", request.path.partition("?")[0], peer, decision.reason)
            body = f"{decision.status} {http.HTTPStatus(decision.status).phrase}: {decision.reason}\n"
            headers = Headers({"Content-Type": "text/plain; charset=utf-8", **SECURITY_HEADERS})
            return Response(
                decision.status, http.HTTPStatus(decision.status).phrase, headers, body.encode("utf-8")
            )
        response = inner(connection, request) if inner is not None else None
        if inspect.isawaitable(response):
            pending = response

            async def later() -> Any:
                return finish(await pending, decision, port)

            return later()
        return finish(response, decision, port)

    process_request.guards = policy  # type: ignore[attr-defined]
    return process_request


@contextmanager
def guard_viser(policy: AccessPolicy) -> Iterator[HookState]:
    """While inside, every websockets server that viser's own code starts checks requests with ``policy``.

    Why a wrapper around ``websockets.asyncio.server.serve``: viser makes its server inside a closure
    (``WebsockServer._background_worker``) with its HTTP handler, and has no hook for the handshake.
    Its one seam is the ``process_request`` it passes to ``websockets.asyncio.server.serve``, a name
    it looks up on the module at each bind attempt; ``ViserServer(...)`` returns once a port is bound.
    So for the span of the constructor that name is wrapped (serialized by a lock) and the guard is put
    in front of viser's handler. Calls from outside viser pass through untouched. ``calls`` says how
    many servers were hooked: zero after the constructor means viser changed how it starts its
    server, and the caller must stop it and refuse to serve (tests check this).
    """
    import websockets.asyncio.server as ws_server

    state = HookState()
    with _HOOK_LOCK:
        original = ws_server.serve

        def serve(*args: Any, **kwargs: Any) -> Any:
            caller = sys._getframe(1).f_globals.get("__name__", "")
            if caller == "viser" or caller.startswith("viser."):
                kwargs["process_request"] = guarded_process_request(policy, kwargs.get("process_request"))
                state.calls += 1
            return original(*args, **kwargs)

        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield state
        finally:
            ws_server.serve = original  # type: ignore[misc]
