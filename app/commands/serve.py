"""``handover-studio serve``: the dashboard (a viser server) on a folder of recordings."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from app.commands._args import int_in
from app.commands._image_limit import add_max_image_pixels
from app.commands._labels_db import add_labels_db
from app.server.access import TOKEN_ENV

log = logging.getLogger("handover_studio.serve")


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="start the dashboard: replay recordings in the browser with the pipelines live",
        description="Serve the dashboard for the recordings under --recordings. Binds to 127.0.0.1 unless "
        "--host says otherwise (0.0.0.0 exposes it on every interface) and prints the URL to open. "
        "Only the dashboard's own pages may control it (a websocket from another site's page is refused). "
        "Off loopback every page and websocket needs a token: one is generated and printed in the URL "
        f"(?token=...) unless --token or ${TOKEN_ENV} sets it.",
    )
    p.add_argument(
        "--recordings",
        type=Path,
        default=Path("recordings"),
        help="folder of recordings (default: recordings)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default: 127.0.0.1; anything else needs a token and is warned about)",
    )
    p.add_argument(
        "--port",
        type=int_in(0, 65535, "a port in 0..65535"),
        default=8080,
        help="port (default: 8080; a busy port moves to the next free one)",
    )
    p.add_argument(
        "--open", dest="initial", default=None, metavar="NAME", help="recording opened in new tabs"
    )
    p.add_argument(
        "--models-dir",
        type=Path,
        default=None,
        help="model weights (default: $HANDOVER_STUDIO_MODELS, else ../shared/models beside the repository)",
    )
    p.add_argument(
        "--result-cache-mb",
        type=int_in(1, 1 << 20, "a size in MB in 1..1048576"),
        default=192,
        help="memory for cached per-frame pipeline results (default 192)",
    )
    p.add_argument(
        "--overlays", choices=("on", "off"), default="on", help="overlays in new tabs (default on)"
    )
    p.add_argument(
        "--token",
        default=None,
        help=f"token every page and websocket must carry (default: ${TOKEN_ENV}; generated off loopback); "
        "8-256 characters from A-Z a-z 0-9 . _ ~ -",
    )
    p.add_argument(
        "--allow-origin",
        dest="allow_origins",
        action="append",
        default=[],
        metavar="ORIGIN",
        help="also accept websockets from pages at ORIGIN (http[s]://host[:port], e.g. a reverse proxy); "
        "repeatable",
    )
    add_max_image_pixels(p)
    p.set_defaults(func=run)
    add_labels_db(p)


def run(args: argparse.Namespace) -> int:
    import os

    from app.server.access import token_from
    from app.server.errors import DashboardError
    from app.server.main import Dashboard
    from app.server.state import ServerConfig

    folder = Path(args.recordings)
    from pipelines.common.detectors import models_dir_from

    models_dir = models_dir_from(args.models_dir)  # else $HANDOVER_STUDIO_MODELS, else ../shared/models
    if not folder.is_dir():
        raise DashboardError(f"{folder}: recordings folder not found")
    from app.labels.store import LabelStore, parse_db

    if parse_db(None)[1] is not None:  # a named database: a wrong URL or password is one line, now
        LabelStore(folder).close()
    token, _ = token_from(args.token, os.environ)
    config = ServerConfig(
        recordings_dir=folder,
        host=args.host,
        port=args.port,
        initial_recording=args.initial,
        models_dir=models_dir,
        overlays_on=args.overlays == "on",
        result_cache_bytes=int(args.result_cache_mb) << 20,
        token=token,
        allowed_origins=tuple(args.allow_origins),
    )
    dash = Dashboard(config).start()
    entries, caches = dash.app.library.scan()
    n, cached = len(entries), sum(c for _, c in caches)
    more = f"; {cached} more in cache folders, not listed, open by path" if cached else ""
    network = dash.network_urls()
    if not dash.access.loopback:
        log.warning(
            "the dashboard listens beyond loopback, on %s: anyone who can reach it and has the token URL "
            "can view and edit the recordings, over plain HTTP (not encrypted); use a trusted network "
            "or an SSH tunnel%s",
            listen_address(config.host, dash.port),
            "" if token else f"; the token is new each start (--token or ${TOKEN_ENV} keeps one)",
        )
    print(
        f"Handover Studio dashboard: {network[0] if network else dash.url}  "
        f"({n} recording{'s' if n != 1 else ''} in {folder}{more})",
        flush=True,
    )
    if not dash.access.loopback:
        print(
            f"  listening on {listen_address(config.host, dash.port)}; also {', '.join([*network[1:], dash.url])}"
        )
    dash.serve_forever()
    return 0


def listen_address(host: str, port: int) -> str:
    """The address a server bound to ``host`` really listens on, as words: ``0.0.0.0:8080 (every IPv4 interface)``."""
    h = host.strip()
    if h == "":
        return f"*:{port} (every interface)"
    if h == "0.0.0.0":
        return f"0.0.0.0:{port} (every IPv4 interface)"
    if h == "::":
        return f"[::]:{port} (every IPv6 interface)"
    return f"[{h}]:{port}" if ":" in h else f"{h}:{port}"
