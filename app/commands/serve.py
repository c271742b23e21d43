"""``handover-studio serve``: the dashboard (a viser server) on a folder of recordings."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="start the dashboard: replay recordings in the browser with the pipelines live",
        description="Serve the dashboard for the recordings under --recordings. Binds to 127.0.0.1 unless "
        "--host says otherwise (0.0.0.0 exposes it on every interface) and prints the URL to open.",
    )
    p.add_argument(
        "--recordings",
        type=Path,
        default=Path("recordings"),
        help="folder of recordings (default: recordings)",
    )
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default: 127.0.0.1)")
    p.add_argument(
        "--port", type=int, default=8080, help="port (default: 8080; a busy port moves to the next free one)"
    )
    p.add_argument(
        "--open", dest="initial", default=None, metavar="NAME", help="recording opened in new tabs"
    )
    p.add_argument(
        "--models-dir", type=Path, default=None, help="model weights (default: $HANDOVER_STUDIO_MODELS)"
    )
    p.add_argument(
        "--result-cache-mb",
        type=int,
        default=192,
        help="memory for cached per-frame pipeline results (default 192)",
    )
    p.add_argument(
        "--overlays", choices=("on", "off"), default="on", help="overlays in new tabs (default on)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import os

    from app.server.main import Dashboard
    from app.server.state import DashboardError, ServerConfig

    folder = Path(args.recordings)
    models_dir = args.models_dir
    if models_dir is None and not os.environ.get("HANDOVER_STUDIO_MODELS"):
        # the project's convention: ../shared/models beside the repository, when it is there
        shared = Path(__file__).resolve().parents[2].parent / "shared" / "models"
        models_dir = shared if shared.is_dir() else None
    if not folder.is_dir():
        raise DashboardError(f"{folder}: recordings folder not found")
    config = ServerConfig(
        recordings_dir=folder,
        host=args.host,
        port=args.port,
        initial_recording=args.initial,
        models_dir=models_dir,
        overlays_on=args.overlays == "on",
        result_cache_bytes=int(args.result_cache_mb) << 20,
    )
    dash = Dashboard(config).start()
    entries, caches = dash.app.library.scan()
    n, cached = len(entries), sum(c for _, c in caches)
    more = f"; {cached} more in cache folders, not listed, open by path" if cached else ""
    print(
        f"Handover Studio dashboard: {dash.url}  ({n} recording{'s' if n != 1 else ''} in {folder}{more})",
        flush=True,
    )
    dash.serve_forever()
    return 0
