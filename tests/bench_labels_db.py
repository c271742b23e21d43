"""Measure the label store's two engines side by side: edits per second from 8 concurrent writers, and
the latency from an edit's commit to another server's tab.

    .venv/bin/python -m tests.bench_labels_db [--seconds 5] [--edits 40] [--pg postgresql://...]

Throughput: 8 processes (each one store, as 8 tabs on 8 dashboards are) draw boxes as fast as they can
for ``--seconds``, each on its own track of one recording (edits of one recording queue on both
engines), then each on its own recording. Latency: a real dashboard (``handover-studio serve
--labels-db ...``, a child process) with a websocket tab open on the recording, paused; this process
commits ``--edits`` edits one at a time, and each is timed from the moment its commit returned to the
moment the tab's websocket received the Labels status line naming the new box. Without ``--pg`` a
throwaway PostgreSQL cluster is started (``app.labels.store_pg_cluster``) and removed after. A third
row runs PostgreSQL with ``synchronous_commit=off`` (not the default: a server crash can then lose
acknowledged edits), which shows how much of its time is the WAL flush at each commit.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
WRITERS = 8
REC = "tiny.mcap"


def _writer(
    folder: str, db: str | None, k: int, own_recording: bool, barrier: Any, seconds: float, out: Any
) -> None:
    from app.labels.store import LabelStore

    store = LabelStore(folder, author=f"w{k}", db=db)
    rec = f"r{k}.mcap" if own_recording else REC
    store.set_box(rec, k + 1, 0, (1, 1, 5, 5))  # connected and warm
    barrier.wait(60)
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        store.set_box(rec, k + 1, n % 300, (1 + n % 50, 2, 10, 10))
        n += 1
    out.put(n)
    store.close()


def throughput(folder: Path, db: str | None, seconds: float, own_recording: bool) -> float:
    ctx = mp.get_context("spawn")
    barrier = ctx.Barrier(WRITERS + 1)
    out = ctx.Queue()
    procs = [
        ctx.Process(target=_writer, args=(str(folder), db, k, own_recording, barrier, seconds, out))
        for k in range(WRITERS)
    ]
    for p in procs:
        p.start()
    barrier.wait(120)
    total = sum(out.get(timeout=seconds + 120) for _ in procs)
    for p in procs:
        p.join(30)
    return total / seconds


def latency(folder: Path, db: str | None, n_edits: int) -> list[float]:
    from app.labels.store import DB_ENV, LabelStore
    from tests.server_support import ViserTestClient

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop(DB_ENV, None)
    args = [str(Path(sys.executable).parent / "handover-studio"), "serve", "--recordings", str(folder)]
    args += ["--open", REC, "--port", "0"] + (["--labels-db", db] if db else [])
    server = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        assert server.stdout is not None
        line = server.stdout.readline()
        m = re.search(r"http://[^:/]+:(\d+)", line)
        if m is None:
            raise RuntimeError(f"the dashboard did not start: {line!r}")
        client = ViserTestClient(int(m.group(1)))
        client.wait_for(lambda: any("Frame **0**" in md for md in client.markdowns()), 120, "the Labels tab")
        store = LabelStore(folder, author="bench", db=db)
        out = []
        for i in range(n_edits):
            box = (float(3 + i % 30), float(4 + (i // 30) % 10), 20.0, 15.0)
            text = ", ".join(f"{v:g}" for v in box)
            store.set_box(REC, 1, 0, box)
            t_commit = time.monotonic()

            def arrived(text: str = text, t_commit: float = t_commit) -> float | None:
                with client._lock:
                    for t, msg in reversed(client.messages):
                        if t < t_commit - 1.0:
                            break
                        if msg.get("type") == "GuiUpdateMessage" and f"`{text}`" in str(msg.get("updates")):
                            return t
                return None

            t_seen = client.wait_for(arrived, 10, f"edit {i} in the other server's tab")
            out.append(max(0.0, t_seen - t_commit) * 1000)
            time.sleep(0.1)
        client.close()
        return out
    finally:
        server.terminate()
        server.wait(20)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--edits", type=int, default=40)
    ap.add_argument(
        "--pg", default=None, help="an existing PostgreSQL database (default: a throwaway cluster)"
    )
    args = ap.parse_args(argv)
    from app.labels.store_pg_cluster import create, destroy
    from tests.test_labels_postgres_live import _write_tiny_recording

    cluster = None
    pg = args.pg
    if pg is None:
        cluster = create()
        pg = cluster.url
    rows = []
    try:
        # the third row: PostgreSQL without waiting for the WAL flush at each commit (libpq's options in
        # the URL), to show what of its time is the fsync SQLite's WAL mode (synchronous=NORMAL) skips
        sep = "&" if "?" in pg else "?"
        no_sync = f"{pg}{sep}options=-csynchronous_commit%3Doff"
        for engine, db in (("sqlite", None), ("postgresql", pg), ("pg no-sync", no_sync)):
            with tempfile.TemporaryDirectory(prefix="bench-labels-db-") as tmp:
                folder = Path(tmp)
                _write_tiny_recording(folder / REC)
                if db is not None:
                    import psycopg

                    with psycopg.connect(db, autocommit=True) as c:  # a fresh start for each run
                        c.execute("DROP SCHEMA public CASCADE")
                        c.execute("CREATE SCHEMA public")
                    from app.labels.store import LabelStore

                    LabelStore(folder, db=db).close()
                one = throughput(folder, db, args.seconds, own_recording=False)
                many = throughput(folder, db, args.seconds, own_recording=True)
                lat = latency(folder, db, args.edits)
                p95 = sorted(lat)[max(0, -(-95 * len(lat) // 100) - 1)]  # nearest rank
                rows.append((engine, one, many, statistics.median(lat), p95, max(lat), len(lat)))
    finally:
        if cluster is not None:
            destroy(cluster)
    load = os.getloadavg()[0]
    print(
        f"{WRITERS} writer processes, {args.seconds:g} s each; {os.cpu_count()} cores, load average {load:.1f}"
    )
    print(f"{'engine':<11} {'1 recording':>14} {'8 recordings':>14}   commit -> other server's tab")
    # pg no-sync: synchronous_commit=off, an acknowledged edit can be lost if the server crashes
    for engine, one, many, med, p95, mx, n in rows:
        print(
            f"{engine:<11} {one:>9.0f} ed/s {many:>9.0f} ed/s   median {med:.0f} ms, p95 {p95:.0f} ms, "
            f"max {mx:.0f} ms ({n} edits)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
