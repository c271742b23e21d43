"""A labelling dashboard in a child process, for the tests of several dashboards on one label database.

    python -m tests.labels_live_child FOLDER TRACK SECONDS   (with $HANDOVER_STUDIO_LABELS_DB set)

It starts the real dashboard (``Dashboard(ServerConfig(...)).start()``, as ``serve`` does) on a free
port, connects a websocket client to it (a browser tab), and labels through the Labels panel's own
shift-drag callback on the image plane, as ``tests/test_labels_server_kill.py`` does: edit ``i`` seeks
the tab to frame ``i % FRAMES`` and draws :func:`box_of` on track ``TRACK``; ``@@ ack i`` is printed
once the callback returned with the edit committed. Failed edits (a database restart) print
``@@ fail i`` and the loop goes on. After ``SECONDS`` it waits until its tab has drawn the database's
latest revision (other servers' edits arrive by themselves, the tab is paused) and prints ``@@ final``
with what the tab drew on every frame and the notifications its websocket received.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

FRAMES = 6
REC = "tiny.mcap"


def box_of(track: int, i: int) -> tuple[float, float, float, float]:
    """The box edit ``i`` of track ``track`` draws (whole pixels: exact through the ray cast)."""
    return (float(2 + i % 25), float(2 + track * 3 + (i // 25) % 5), float(20 + (i // 125) % 10), 15.0)


def wait(pred: Any, what: str, timeout: float = 60.0) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = pred()
        if out:
            return out
        time.sleep(0.005)
    print("@@ TIMEOUT", what, flush=True)
    sys.exit(3)


def main(folder: str, track: int, seconds: float) -> int:
    from app.server.main import Dashboard
    from app.server.panels.playback import seek
    from app.server.state import ServerConfig
    from tests.server_support import ViserTestClient, labels_tab_ready

    dash = Dashboard(ServerConfig(recordings_dir=Path(folder), port=0, initial_recording=REC)).start()
    client = ViserTestClient(dash.port)

    cs, tab = wait(lambda: labels_tab_ready(dash), "the tab's labels panel, image plane and box handles")
    plane = tab.view2d.plane
    assert not cs.playback.playing
    (draw,) = [e.callback for e in plane._impl.drag_cb if e.modifier == "shift"]
    tab.track_id = track
    print(f"@@ ready {dash.port} {tab.store.session}", flush=True)
    t_end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < t_end:
        f = i % FRAMES
        seek(cs, f)
        wait(lambda f=f: tab.frame == f and cs.playback.index == f, f"frame {f} on screen")
        x, y, w, h = box_of(track, i)
        w0 = tab.view2d.frame_pixel_to_world(np.array([[x, y]], float))[0]
        w1 = tab.view2d.frame_pixel_to_world(np.array([[x + w, y + h]]))[0]
        n_hist = _n_own(tab)
        for phase, end in (("start", w0), ("update", (w0 + w1) / 2), ("end", w1)):
            ev = SimpleNamespace(phase=phase, start_position=tuple(w0), end_position=tuple(end))
            asyncio.run(draw(ev))
        after = _n_own(tab)
        if n_hist is not None and after == n_hist + 1:
            print("@@ ack", i, flush=True)  # the callback returned with the edit committed
        else:
            print("@@ fail", i, flush=True)
            time.sleep(0.05)
        i += 1
    # the tab is paused: only the other servers' notifications make it redraw; wait for the last one
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            rev = tab.store.revision(REC)
        except Exception:  # noqa: BLE001 - the database is restarting
            time.sleep(0.1)
            continue
        time.sleep(0.5)  # the other dashboards may still be finishing their last edit
        if tab.store.revision(REC) == rev and tab.drawn and tab.drawn[1] == rev:
            break
    # the revision the overlay drew last, before the calls below draw again
    drawn_rev = tab.drawn[1] if tab.drawn else None
    waited = round(time.monotonic() - (deadline - 20), 2)
    drawn = {f: [[b.track_id, *b.box_xywh] for b in _boxes(tab, f)] for f in range(FRAMES)}
    notes = [
        (m["props"]["title"], m["props"]["body"])
        for m in client.of_type("NotificationShowMessage") + client.of_type("NotificationUpdateMessage")
    ]
    final = {"drawn_rev": drawn_rev, "rev": tab.store.revision(REC), "waited_s": waited}
    print("@@ final " + json.dumps({**final, "boxes": drawn, "notes": notes}), flush=True)
    client.close()
    dash.stop()
    return 0


def _n_own(tab: Any) -> int | None:
    try:
        return sum(1 for e in tab.store.history(REC, limit=100_000) if e.session == tab.store.session)
    except Exception:  # noqa: BLE001 - the database is away
        return None


def _boxes(tab: Any, frame: int) -> list[Any]:
    """What the tab's labels overlay draws on ``frame``, every track in track order."""
    boxes, _rubber = tab.overlay_boxes(frame)
    return sorted(boxes, key=lambda b: b.track_id)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3])))
