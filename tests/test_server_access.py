"""Only the dashboard's own pages control it: the Origin check, the token, the hook into viser.

Raw handshakes use the ``websockets`` client (it sends no ``Origin`` unless told, like any non-browser
client); the token over a real page uses Chromium. Token enforcement is tested while binding
127.0.0.1 by setting a token explicitly, plus one in-process ``serve --host 0.0.0.0``.
"""

from __future__ import annotations

import asyncio
import functools
import time
import types
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import viser
import websockets
from websockets.typing import Subprotocol

from app.server import access
from app.server.access import AccessConfigError, AccessPolicy, decide, make_policy, normalize_origin
from app.server.main import Dashboard
from app.server.state import ServerConfig

TOKEN = "right-token-0123456789"


# --------------------------------------------------------------------------------------------------
# Pure core
# --------------------------------------------------------------------------------------------------


def _h(**kw: str) -> list[tuple[str, str]]:
    return [(k.replace("_", "-"), v) for k, v in kw.items()]


def _ws(host: str, origin: str | None = None, **kw: str) -> list[tuple[str, str]]:
    pairs = [("Host", host), ("Upgrade", "websocket"), *_h(**kw)]
    return pairs + ([("Origin", origin)] if origin is not None else [])


def test_origins_are_normalized_and_bad_ones_refused() -> None:
    assert normalize_origin("HTTP://Lab-PC:80/") == "http://lab-pc"
    assert normalize_origin("https://proxy.example:8443") == "https://proxy.example:8443"
    assert normalize_origin("http://[::1]:9000") == "http://[::1]:9000"
    for bad in ("null", "*", "lab-pc:8080", "ftp://x", "http://x/path", "http://x:99999", "http://a@b"):
        with pytest.raises(AccessConfigError, match="--allow-origin"):
            normalize_origin(bad)


def test_websocket_origin_must_be_the_server_itself() -> None:
    p = AccessPolicy()
    ok = [
        ("localhost:8080", "http://localhost:8080"),
        ("127.0.0.1:8080", "http://127.0.0.1:8080"),
        ("[::1]:8080", "http://[::1]:8080"),
        ("localhost:8080", "http://127.0.0.1:8080"),  # two loopback names, same port: same server
        ("127.0.0.1:8080", "http://[::1]:8080"),
        ("localhost", "http://localhost:80"),
    ]
    for host, origin in ok:
        assert decide(p, "/", _ws(host, origin), 8080).allowed, (host, origin)
    refused = [
        ("127.0.0.1:8080", "http://evil.example"),
        ("127.0.0.1:8080", "http://127.0.0.1:9999"),  # another local app (same site, other port)
        ("127.0.0.1:8080", "null"),  # a sandboxed iframe or file:// page of any site
        ("127.0.0.1:8080", "https://127.0.0.1:8443"),
        ("127.0.0.1:8080", "not an origin"),
    ]
    for host, origin in refused:
        d = decide(p, "/", _ws(host, origin), 8080)
        assert (d.allowed, d.status) == (False, 403), (host, origin)
        assert "only the dashboard's own pages" in d.reason
    # two Origin headers: refused, whatever they say
    two = [*_ws("localhost:8080", "http://localhost:8080"), ("Origin", "http://evil.example")]
    assert not decide(p, "/", two, 8080).allowed
    odd = [("Host", "localhost:8080"), ("Upgrade", "h2c, WebSocket"), ("Origin", "http://evil.example")]
    assert not decide(p, "/", odd, 8080).allowed
    # no Origin: not a web page; allowed on loopback without a token
    assert decide(p, "/", _ws("127.0.0.1:8080"), 8080).allowed
    # a plain GET carries no Origin check (a page cannot read another origin's response)
    assert decide(p, "/", [("Host", "localhost:8080"), ("Origin", "http://evil.example")], 8080).allowed


def test_on_the_network_origin_follows_the_host_header_and_allow_origin() -> None:
    p = make_policy("0.0.0.0", TOKEN, ["http://proxy.example:9000"])
    assert not p.loopback and p.token == TOKEN
    cookie = f"{p.cookie_name(8080)}={TOKEN}"
    assert decide(p, "/", _ws("10.1.2.3:8080", "http://10.1.2.3:8080", Cookie=cookie), 8080).allowed
    assert decide(p, "/", _ws("lab-pc:8080", "http://LAB-PC:8080", Cookie=cookie), 8080).allowed
    assert decide(p, "/", _ws("10.1.2.3:8080", "http://proxy.example:9000", Cookie=cookie), 8080).allowed
    # a page at localhost on the *browser's* machine is not this server when the socket goes elsewhere
    assert not decide(p, "/", _ws("10.1.2.3:8080", "http://localhost:8080", Cookie=cookie), 8080).allowed
    assert not decide(p, "/", _ws("10.1.2.3:8080", "http://evil.example", Cookie=cookie), 8080).allowed


def test_loopback_refuses_a_foreign_host_header() -> None:
    """DNS rebinding: evil.example resolving to 127.0.0.1 makes its page same-origin with the socket."""
    p = AccessPolicy()
    d = decide(p, "/", _ws("evil.example:8080", "http://evil.example:8080"), 8080)
    assert not d.allowed and "loopback" in d.reason
    assert not decide(p, "/", [("Host", "evil.example:8080")], 8080).allowed
    assert not decide(p, "/", [], 8080).allowed  # no Host at all
    # an --allow-origin host is known, and so is the configured bind name
    p2 = make_policy("127.0.0.1", None, ["http://tunnel.example:8080"])
    assert decide(p2, "/", [("Host", "tunnel.example:8080")], 8080).allowed


def test_token_by_query_cookie_or_header_and_nothing_else() -> None:
    p = make_policy("127.0.0.1", TOKEN)
    page = [("Host", "localhost:8080")]
    d = decide(p, "/", page, 8080)
    assert (d.allowed, d.status) == (False, 403) and d.reason.startswith("no token")
    d = decide(p, "/?token=wrong-token-000", page, 8080)
    assert not d.allowed and d.reason.startswith("wrong token")
    d = decide(p, f"/?token={TOKEN}", page, 8080)
    assert d.allowed and d.set_cookie  # the page sets the cookie its websocket will carry
    d = decide(p, "/", [*page, ("Cookie", f"other=1; {p.cookie_name(8080)}={TOKEN}")], 8080)
    assert d.allowed and not d.set_cookie
    assert not decide(p, "/", [*page, ("Cookie", f"{p.cookie_name(9090)}={TOKEN}")], 8080).allowed
    assert not decide(p, "/", [*page, ("Cookie", f"{p.cookie_name(8080)}={TOKEN}x")], 8080).allowed
    assert decide(p, "/", [*page, ("Authorization", f"token {TOKEN}")], 8080).allowed
    assert not decide(p, "/", [*page, ("Authorization", "token nope-nope-nope")], 8080).allowed
    # a websocket given the query token is let in, but a 101 carries no cookie
    d = decide(p, f"/?token={TOKEN}", _ws("localhost:8080", "http://localhost:8080"), 8080)
    assert d.allowed and not d.set_cookie
    # a non-ASCII guess is just wrong, not an exception
    assert not decide(p, "/?token=%C3%A9t%C3%A9-%C3%A9t%C3%A9", page, 8080).allowed


def test_policy_needs_a_token_off_loopback() -> None:
    assert make_policy("127.0.0.1", None).token is None
    assert make_policy("localhost", None).loopback
    for host in ("0.0.0.0", "::", "", "10.1.2.3"):
        p = make_policy(host, None)
        assert not p.loopback and p.token is not None and len(p.token) >= 32, host
    assert make_policy("0.0.0.0", None).token != make_policy("0.0.0.0", None).token
    with pytest.raises(AccessConfigError, match="8 to 256"):
        make_policy("0.0.0.0", "short")
    with pytest.raises(AccessConfigError, match=r"\$HANDOVER_STUDIO_TOKEN"):
        access.token_from(None, {"HANDOVER_STUDIO_TOKEN": "has space in it"})
    assert access.token_from(None, {"HANDOVER_STUDIO_TOKEN": ""}) == (None, "")
    assert access.token_from(None, {"HANDOVER_STUDIO_TOKEN": TOKEN})[0] == TOKEN
    assert access.token_from("from-the-flag-1", {"HANDOVER_STUDIO_TOKEN": TOKEN})[0] == "from-the-flag-1"


def test_urls() -> None:
    assert access.url_for("localhost", 8080, None) == "http://localhost:8080"
    assert access.url_for("::1", 8080, TOKEN) == f"http://[::1]:8080/?token={TOKEN}"
    assert access.local_host_for("0.0.0.0") == "127.0.0.1"
    assert access.local_host_for("::") == "::1"
    assert access.local_host_for("127.0.0.1") == "localhost"
    from app.commands.serve import listen_address

    assert listen_address("0.0.0.0", 8080) == "0.0.0.0:8080 (every IPv4 interface)"
    assert listen_address("::", 8080) == "[::]:8080 (every IPv6 interface)"
    assert listen_address("", 8080) == "*:8080 (every interface)"
    assert listen_address("10.1.2.3", 8080) == "10.1.2.3:8080"


# --------------------------------------------------------------------------------------------------
# A live dashboard
# --------------------------------------------------------------------------------------------------


def _serve(tmp: Path, **config: Any) -> Dashboard:
    from tests.server_support import write_recording

    root = tmp / "recordings"
    if not root.is_dir():
        write_recording(root / "scene.mcap", frames=6, width=160, height=120, with_depth=False)
    return Dashboard(ServerConfig(recordings_dir=root, port=0, **config), pipelines={}).start()


@pytest.fixture(scope="module")
def token_dash(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Dashboard]:
    d = _serve(tmp_path_factory.mktemp("access"), token=TOKEN)
    try:
        yield d
    finally:
        d.stop()


def _handshake(
    port: int, *, origin: str | None = None, cookie: str | None = None, query: str = ""
) -> tuple[int, list[dict[str, Any]]]:
    """(HTTP status, the messages received in the first second): 101 when the socket opened."""
    from app.server.browser import decode_window

    async def go() -> tuple[int, list[dict[str, Any]]]:
        headers = {"Cookie": cookie} if cookie else {}
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}/{query}",
                origin=origin,  # type: ignore[arg-type]
                additional_headers=headers,
                subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
                max_size=None,
            )
        except websockets.InvalidStatus as e:
            return e.response.status_code, []
        got: list[dict[str, Any]] = []
        try:
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline:
                try:
                    raw = await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
                except TimeoutError:
                    break
                if isinstance(raw, bytes):
                    got.extend(decode_window(raw))
        finally:
            await ws.close()
        return 101, got

    return asyncio.run(go())


def _get(url: str, headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def _cookie(d: Dashboard) -> str:
    return f"{d.access.cookie_name(d.port)}={TOKEN}"


def test_foreign_origin_is_refused_before_any_message(token_dash: Dashboard) -> None:
    d = token_dash
    before = len(d.app.clients)
    status, msgs = _handshake(d.port, origin="http://evil.example", cookie=_cookie(d))
    assert (status, msgs) == (403, [])
    status, msgs = _handshake(d.port, origin=f"http://127.0.0.1:{d.port + 1}", cookie=_cookie(d))
    assert (status, msgs) == (403, [])
    time.sleep(0.2)
    assert len(d.app.clients) == before  # no tab was ever built for them


def test_websocket_needs_the_token(token_dash: Dashboard) -> None:
    d = token_dash
    own = f"http://127.0.0.1:{d.port}"
    assert _handshake(d.port, origin=own) == (403, [])  # missing
    assert _handshake(d.port, origin=own, cookie=f"{d.access.cookie_name(d.port)}=wrong-token-000") == (
        403,
        [],
    )
    assert _handshake(d.port, query="?token=wrong-token-000") == (403, [])
    status, msgs = _handshake(d.port, origin=own, cookie=_cookie(d))
    assert status == 101
    # viser's replay of the shared state (theme, panel layout) arrives at once
    assert any(str(m.get("type")).startswith("GuiSetPanel") for m in msgs), [m.get("type") for m in msgs]
    # a non-browser client may carry it in the query instead
    assert _handshake(d.port, query=f"?token={TOKEN}")[0] == 101


def test_http_page_and_assets_need_the_token(token_dash: Dashboard) -> None:
    d = token_dash
    base = f"http://127.0.0.1:{d.port}"
    for path in ("/", "/index.html", "/?token=wrong-token-000", "/does-not-exist.js"):
        status, _, body = _get(base + path)
        assert status == 403, path
        assert b"<html" not in body.lower() and b"token" in body, path
    status, headers, body = _get(d.url)
    assert status == 200 and b"<html" in body.lower()
    cookie = headers["Set-Cookie"]
    assert cookie.startswith(f"{d.access.cookie_name(d.port)}={TOKEN};")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert headers["Content-Security-Policy"] == "frame-ancestors 'none'"
    status, headers, body = _get(base + "/", {"Cookie": _cookie(d)})
    assert status == 200 and "Set-Cookie" not in headers


@pytest.mark.browser
@pytest.mark.slow
def test_the_token_url_loads_the_gui_in_chromium(token_dash: Dashboard) -> None:
    from tests.browser import BrowserUnavailable, chromium_page

    d = token_dash
    try:
        ctx = chromium_page(1100, 700)
        _browser, page = ctx.__enter__()
    except BrowserUnavailable as e:
        pytest.skip(str(e))
    try:
        page.goto(f"http://127.0.0.1:{d.port}/")
        assert "403" in page.content() and "token" in page.content()
        before = len(d.app.clients)
        page.goto(d.url)
        # the GUI arrives over the websocket, which carries the cookie the page response set
        page.get_by_text("Frame 0 /").first.wait_for(timeout=60_000)
        assert len(d.app.clients) == before + 1
        # the cookie alone is enough afterwards (on the same host name: cookies are per host)
        assert d.url.startswith(f"http://localhost:{d.port}/?token=")
        page.goto(f"http://localhost:{d.port}/")
        page.get_by_text("Frame 0 /").first.wait_for(timeout=60_000)
        deadline = time.monotonic() + 15
        while len(d.app.clients) != before + 1 and time.monotonic() < deadline:
            time.sleep(0.1)  # the first tab goes away with its page
        assert len(d.app.clients) == before + 1
    finally:
        ctx.__exit__(None, None, None)


def test_allow_origin_admits_that_origin(tmp_path: Path) -> None:
    d = _serve(tmp_path, allowed_origins=("http://proxy.example:9000",))
    try:
        assert d.token is None and d.url == f"http://localhost:{d.port}"
        assert _handshake(d.port, origin="http://proxy.example:9000")[0] == 101
        assert _handshake(d.port, origin="http://proxy.example:9001") == (403, [])
        assert _handshake(d.port, origin="http://evil.example") == (403, [])
        assert _handshake(d.port, origin=f"http://localhost:{d.port}")[0] == 101
        assert _handshake(d.port)[0] == 101  # no Origin, no token on loopback: a script, not a page
    finally:
        d.stop()


def test_start_fails_loudly_when_viser_bypasses_the_hook(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """If a viser upgrade starts its server some other way, the guard is never called: refuse to serve."""
    import websockets.asyncio.server as ws_server
    from viser.infra import _infra

    assert _infra.websockets.asyncio.server is ws_server  # the seam guard_viser relies on
    # as if viser had done ``from websockets.asyncio.server import serve``: the module-level name
    # guard_viser wraps is not the one it calls
    frozen = types.SimpleNamespace(
        asyncio=types.SimpleNamespace(server=types.SimpleNamespace(serve=ws_server.serve)),
        exceptions=websockets.exceptions,
        datastructures=websockets.datastructures,
    )
    monkeypatch.setattr(_infra, "websockets", frozen)
    with pytest.raises(access.AccessHookError, match="refusing to serve unguarded"):
        _serve(tmp_path, token=TOKEN)


def test_the_hook_wraps_only_viser_and_is_removed_after(tmp_path: Path) -> None:
    import websockets.asyncio.server as ws_server

    original = ws_server.serve
    d = _serve(tmp_path)
    try:
        assert ws_server.serve is original
    finally:
        d.stop()

    async def not_viser() -> Any:
        async def handler(connection: Any) -> None:
            return None

        async with ws_server.serve(handler, "127.0.0.1", 0) as server:
            return server.process_request

    with access.guard_viser(AccessPolicy(token=TOKEN)) as hook:
        assert ws_server.serve is not original
        assert asyncio.run(not_viser()) is None  # a server that is not viser's: untouched
    assert hook.calls == 0 and ws_server.serve is original


# --------------------------------------------------------------------------------------------------
# The serve command
# --------------------------------------------------------------------------------------------------


def test_serve_refuses_bad_tokens_and_origins(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    (tmp_path / "rec").mkdir()
    assert main(["serve", "--recordings", str(tmp_path / "rec"), "--token", "short"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--token" in err[0] and "8 to 256" in err[0]
    assert main(["serve", "--recordings", str(tmp_path / "rec"), "--allow-origin", "null"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--allow-origin 'null'" in err[0]


def test_serve_on_every_interface_warns_and_prints_the_token_url(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], caplog: Any
) -> None:
    from app.cli import main
    from tests.server_support import write_recording

    root = tmp_path / "rec"
    write_recording(root / "scene.mcap", frames=4, width=160, height=120, with_depth=False)
    monkeypatch.delenv("HANDOVER_STUDIO_TOKEN", raising=False)
    seen: dict[str, Any] = {}

    def serve_once(self: Dashboard) -> None:
        # what a browser on this machine gets from the printed URL, and without the token
        seen["url"] = self.url
        seen["with"] = _get(self.url)[0]
        seen["without"] = _get(f"http://127.0.0.1:{self.port}/")[0]
        seen["ws"] = _handshake(self.port, origin=f"http://127.0.0.1:{self.port}")[0]
        self.stop()

    monkeypatch.setattr(Dashboard, "serve_forever", serve_once)
    caplog.set_level("WARNING")
    assert main(["serve", "--recordings", str(root), "--host", "0.0.0.0", "--port", "0"]) == 0
    out = capsys.readouterr().out
    warning = " ".join(r.getMessage() for r in caplog.records if r.name == "handover_studio.serve")
    assert "beyond loopback" in warning and "0.0.0.0:" in warning and "every IPv4 interface" in warning
    line = next(x for x in out.splitlines() if x.startswith("Handover Studio dashboard: "))
    printed = line.split(": ", 1)[1].split()[0]
    token = printed.split("?token=", 1)[1]
    assert len(token) >= 32 and "localhost" not in printed
    assert f"listening on 0.0.0.0:{seen['url'].split(':')[2].split('/')[0]}" in out
    assert seen["url"] == f"{seen['url'].split('/?')[0]}/?token={token}" and seen["url"] in out
    assert (seen["with"], seen["without"], seen["ws"]) == (200, 403, 403)


# --------------------------------------------------------------------------------------------------
# Paths: nothing outside the recordings folder opens from "Open path", nothing outside viser's client
# folder comes back over HTTP
# --------------------------------------------------------------------------------------------------


def _outside_files(tmp: Path) -> tuple[Path, Path]:
    """A real recording beside the folder (it would open if a path reached it) and links to it inside."""
    from tests.server_support import write_recording

    root = tmp / "recordings"
    write_recording(root / "a_scene.mcap", frames=3, width=64, height=48, with_depth=False)  # opens first
    outside = tmp / "secret" / "outside.mcap"
    write_recording(outside, frames=3, width=64, height=48, with_depth=False)
    (root / "link.mcap").symlink_to(outside)
    (root / "linked_dir").symlink_to(outside.parent, target_is_directory=True)
    return root, outside


OPEN_PATH_PROBES = (
    "../secret/outside.mcap",
    "../secret/outside",
    "../../secret/outside.mcap",
    "./../secret/outside.mcap",
    "scene.mcap/../../secret/outside.mcap",
    "{outside}",
    "{outside_stem}",
    "{root}/../secret/outside.mcap",
    "//{outside}",
    "link.mcap",
    "link",
    "linked_dir/outside.mcap",
    "linked_dir",
    "/etc/passwd",
    "/etc",
    "/",
    "..",
    "../secret",
    "~/../../etc/passwd",
    "%2e%2e/secret/outside.mcap",
    "..\\secret\\outside.mcap",
    " ../secret/outside.mcap ",
    "/proc/self/environ",
)


def test_open_path_refuses_every_way_out_of_the_folder(tmp_path: Path) -> None:
    from tests.server_support import ViserTestClient

    root, outside = _outside_files(tmp_path)
    d = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines={}).start()
    c = ViserTestClient(d.port)
    try:
        c.wait_for(
            lambda: any("**a_scene.mcap**" in m for m in c.markdowns()), timeout=30, what="a_scene.mcap"
        )

        def notes() -> list[str]:
            return [
                f"{m['props']['title']}: {m['props']['body']}" for m in c.of_type("NotificationShowMessage")
            ]

        for probe in OPEN_PATH_PROBES:
            path = probe.format(outside=outside, outside_stem=outside.with_suffix(""), root=root)
            seen = len(notes())
            c.set_value("Open path", path)
            time.sleep(0.05)
            c.click("Open")
            note = c.wait_for(functools.partial(lambda n: notes()[n:], seen), what=f"the answer to {path!r}")[
                0
            ]
            assert note.startswith("Cannot open recording: "), (path, note)
            assert any(
                w in note for w in ("outside the recordings folder", "no such recording", "not a recording")
            ), (path, note)
        # the tab still shows its own recording, the only one open
        assert [r.path for r in d.app.library.open_recordings()] == [(root / "a_scene.mcap").resolve()]
    finally:
        c.close()
        d.stop()


HTTP_PROBES = (
    "/../../../../../../etc/passwd",
    "/..%2f..%2f..%2f..%2f..%2fetc%2fpasswd",
    "/%2e%2e/%2e%2e/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/%2e%2e%2f%2e%2e%2f%2e%2e%2fetc%2fpasswd",
    "/..\\..\\..\\..\\..\\etc\\passwd",
    "/..%5c..%5c..%5c..%5cetc%5cpasswd",
    "/%252e%252e/%252e%252e/%252e%252e/etc/passwd",
    "//etc/passwd",
    "/%2fetc%2fpasswd",
    "/etc/passwd",
    "/./../../../etc/passwd",
    "/assets/../../../../../etc/passwd",
    "/index.html/../../../../../etc/passwd",
    "/..;/..;/..;/etc/passwd",
    "/....//....//....//etc/passwd",
    "/%c0%ae%c0%ae/%c0%ae%c0%ae/%c0%ae%c0%ae/etc/passwd",
    "/..%00/..%00/etc/passwd",
    "/..",
    "/%2e%2e",
    "/../__init__.py",
    "/../../__init__.py",
    "/../../../_viser.py",
    "/{root}/a_scene.mcap",
)


def test_http_serves_nothing_outside_the_client_folder(tmp_path: Path) -> None:
    import http.client

    import viser as viser_pkg

    root, _ = _outside_files(tmp_path)
    d = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines={}).start()
    package = Path(viser_pkg.__file__).parent
    secrets = [
        Path("/etc/passwd").read_bytes()[:64],
        (package / "__init__.py").read_bytes()[:64],
        (package / "_viser.py").read_bytes()[:64],
        (root / "a_scene.mcap").read_bytes()[:64],
    ]
    try:
        conn = http.client.HTTPConnection("127.0.0.1", d.port, timeout=10)
        conn.request("GET", "/")
        index = conn.getresponse().read()
        assert b"<html" in index.lower()
        for probe in HTTP_PROBES:
            path = probe.format(root=str(root).lstrip("/"))
            conn = http.client.HTTPConnection("127.0.0.1", d.port, timeout=10)
            conn.putrequest("GET", path, skip_host=False, skip_accept_encoding=True)
            conn.endheaders()
            r = conn.getresponse()
            body = r.read()
            conn.close()
            assert r.status in (400, 403, 404) or body == index, (path, r.status, body[:80])
            assert not any(s and s in body for s in secrets), (path, body[:80])
    finally:
        d.stop()
