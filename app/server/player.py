"""The per-tab player: a thread that follows the tab's playback clock and sends what the tab shows.

Each tab renders on its own thread, so a slow tab never slows another. The clock decides the frame;
a frame that is due while the previous one is still being sent is skipped (and viser's outgoing
buffer keeps only the newest image per node), so a browser that falls behind drops frames instead
of queueing them.

With pipelines on and playing, the tab shows the newest frame whose results are all ready (playback
then runs at the pipelines' own rate); paused or seeking, the frame shows at once and its overlays
follow when computed.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from app.server.panels import overlays as overlays_panel
from app.server.panels import pipelines as pipelines_panel
from app.server.panels import playback as playback_panel
from app.server.scene.drawers import present_overlays, render_2d
from app.server.state import AppState
from app.server.tabs import VIEW_2D, ClientState
from pipelines.common.types import Frame

log = logging.getLogger("handover_studio.server.player")


def results_for(cs: ClientState, index: int) -> tuple[dict[str, Any], list[str]]:
    """Cached results of the tab's active pipelines at ``index``, and the names still missing."""
    out: dict[str, Any] = {}
    missing: list[str] = []
    for name, w in pipelines_panel.active_workers(cs).items():
        r = w.cached(index)
        if r is not None:
            out[name] = r
        elif not w.done(index):  # failed frames are not waited for
            missing.append(name)
    return out, missing


def request_results(cs: ClientState, index: int, *, catch_up: bool = True) -> None:
    for w in pipelines_panel.active_workers(cs).values():
        w.request(cs.client_id, index, catch_up=catch_up)


def render(app: AppState, cs: ClientState, index: int) -> None:
    """Send frame ``index`` of the tab's recording with everything the tab has switched on."""
    rec = cs.recording
    if rec is None:
        return
    t0 = time.perf_counter()
    results, _ = results_for(cs, index)
    enabled = overlays_panel.effective_overlays(cs)
    view2d = cs.extras.get("view2d")
    scene3d = cs.extras.get("scene3d")
    client = cs.client
    # Fast path: the bare raw frame in the 2D view is the recorded JPEG, sent without re-encoding.
    jpeg = None
    if view2d is not None and cs.view == VIEW_2D and not enabled and not cs.undistort:
        jpeg = rec.encoded_color(index)
    if jpeg is not None and view2d is not None and view2d.size == jpeg[1] and view2d.plane is not None:
        frame = Frame(index=index, t_ns=int(rec.timeline_ns[index]))
    else:
        jpeg = None
        frame = rec.frame(index)
    t_decode = time.perf_counter()
    timings: dict[str, float] = {"decode": (t_decode - t0) * 1e3}
    with client.atomic():
        if jpeg is not None:
            assert view2d is not None
            view2d.show_jpeg(*jpeg)
        elif frame.color is None:
            why = (frame.extras.get("errors") or {}).get("color")  # the decoder's reason, when it refused it
            body = f"{rec.name}: frame {index} has no colour image" + (f": {why}" if why else "")
            cs.notify("No image", body, color="yellow", seconds=4)
        else:
            disp = render_2d(frame, results, enabled, undistort=cs.undistort, extras=cs.extras)
            timings["draw"] = (time.perf_counter() - t_decode) * 1e3
            if disp is not None and view2d is not None and cs.view == VIEW_2D:
                view2d.show(disp)
            if scene3d is not None and cs.view != VIEW_2D:
                scene3d.update(frame, results, cs.extras.get("layers3d", {}), disp)
        _notify_stream_errors(cs, frame)
        cs.shown_index = index
        playback_panel.update_status(cs)
        pipelines_panel.update_pipeline_status(app, cs, index)
        if enabled:
            overlays_panel.update_legend(cs, present_overlays(frame, results))
        pipelines_panel.update_latency_plot(app, cs)
        for listener in list(app.frame_listeners):
            try:
                listener(cs, frame)
            except Exception as e:
                app.report_error("Frame listener", e, cs)
    client.flush()  # send now rather than at the end of viser's 16 ms batching window
    timings["total"] = (time.perf_counter() - t0) * 1e3
    cs.last_render_ms = timings
    cs.rendered_frames += 1


def _notify_stream_errors(cs: ClientState, frame: Frame) -> None:
    """A notification, once per tab, recording and stream, for a stream other than colour whose message was
    refused or could not be decoded (depth declaring 30000x30000, say); colour has its own "No image"."""
    errors = frame.extras.get("errors") or {}
    rec = cs.recording
    if rec is None:
        return
    seen: set[tuple[str, str]] = cs.extras.setdefault("stream_errors_notified", set())
    for role, why in errors.items():
        if role == "color" or (rec.name, role) in seen:
            continue
        seen.add((rec.name, role))
        cs.notify("Stream not shown", f"{rec.name}: frame {frame.index}: {role}: {why}", color="yellow")


class Player:
    """The render thread of one tab."""

    def __init__(self, app: AppState, cs: ClientState) -> None:
        self.app = app
        self.cs = cs
        self._thread = threading.Thread(target=self._run, name=f"player-{cs.client_id}", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    def _choose(self) -> int | None:
        """The frame to show now, or ``None`` to keep the current one."""
        cs = self.cs
        with cs.lock:
            pb = cs.playback
            if pb is None or cs.recording is None:
                return None
            target = pb.tick()
            playing = pb.playing
        workers = pipelines_panel.active_workers(cs)
        if not workers:
            return target
        if playing and len(workers) > 1:
            # All pipelines on one frame: asked for the clock's frame on every tick, each worker took
            # whatever was newest when it freed up, so they finished different frames and few frames ever
            # had every result (0.3 complete frames/s against 3 offline). The frame asked for stays the
            # same until all its results are in (or the clock went back, or far past it).
            pending = cs.extras.get("pipelines_pending")
            if (
                pending is None
                or target < pending
                or target - pending > 30
                or not results_for(cs, pending)[1]
            ):
                pending = target
            cs.extras["pipelines_pending"] = pending
            if results_for(cs, pending)[1]:
                # a tracker feeding the pose pipeline skips the frames in between, as while playing: the
                # pose pipeline waits for its box
                request_results(cs, pending, catch_up=not _box_sharing(workers))
                _ask_ahead(cs, workers, pending, target)
            _, missing = results_for(cs, target)
        else:
            cs.extras.pop("pipelines_pending", None)
            cs.extras.pop("pipelines_ahead", None)
            _, missing = results_for(cs, target)
            if missing:
                request_results(cs, target)
        if playing and missing:
            # Show the newest frame that is complete (set by the result listener), not a bare one.
            ready = cs.extras.pop("ready_index", None)
            if ready is not None and ready != cs.shown_index:
                return int(ready)
            return None if cs.shown_index >= 0 else target
        return target

    def _run(self) -> None:
        cs, app = self.cs, self.app
        min_interval = 1.0 / max(app.config.max_fps, 1.0)
        last = 0.0
        while not cs.closed:
            try:
                forced = cs.dirty.is_set()
                cs.dirty.clear()
                index = self._choose()
                if index is not None and (forced or index != cs.shown_index):
                    wait = min_interval - (time.monotonic() - last)
                    if wait > 0:
                        time.sleep(wait)
                    last = time.monotonic()
                    render(app, cs, index)
            except Exception as e:  # a bad frame must not stop the tab
                app.report_error("Playback", e, cs)
                with cs.lock:
                    if cs.playback is not None:
                        cs.playback.pause()
                time.sleep(0.2)
            with cs.lock:
                pb = cs.playback
                timeout = pb.next_due_s() if pb is not None and pb.playing else 0.25
            if timeout > 0:
                cs.dirty.wait(min(timeout, 0.25))


def _box_sharing(workers: dict[str, Any]) -> bool:
    """Some active worker takes its object box from another (the pose pipeline from the tracker)."""
    return any(getattr(w, "box_source", None) is not None for w in workers.values())


def _ask_ahead(cs: ClientState, workers: dict[str, Any], pending: int, clock: int) -> None:
    """The pose pipeline needs the tracker's box of its frame, so the two cannot work on one frame at once:
    once the tracker is done with the frame the pose pipeline works on, it goes on to the clock's frame
    (without stepping the frames in between, as while playing), which is the frame asked of both next."""
    if clock <= pending or cs.extras.get("pipelines_ahead_of") == pending:
        return
    for w in workers.values():
        feeds = any(getattr(o, "box_source", None) is w for o in workers.values())
        if feeds and w.done(pending):
            cs.extras["pipelines_ahead_of"] = pending  # once for each frame
            cs.extras["pipelines_ahead"] = clock
            w.request(cs.client_id, clock, catch_up=False)


def on_result(app: AppState, worker: Any, index: int) -> None:
    """A worker finished ``index``: redraw the tabs that show it (or wait for it while playing)."""
    for cs in app.client_states():
        workers = pipelines_panel.active_workers(cs)
        if worker not in workers.values():
            continue
        pb = cs.playback
        if pb is None:
            continue
        _, missing = results_for(cs, index)
        if missing:
            if pb.playing and cs.extras.get("pipelines_pending") == index:
                _ask_ahead(cs, workers, index, int(pb.index))
            continue
        if pb.playing:
            cs.extras["ready_index"] = index
            if len(workers) > 1 and cs.extras.get("pipelines_pending") == index:
                # ask for the clock's frame now (or the one the tracker went ahead to): the pipelines
                # compute it while this one is drawn
                ahead = cs.extras.pop("pipelines_ahead", None)
                if cs.extras.get("pipelines_ahead_of") != index:
                    ahead = None  # asked ahead of another frame
                nxt = int(ahead) if ahead is not None and ahead > index else int(pb.index)
                if nxt > index and results_for(cs, nxt)[1]:
                    cs.extras["pipelines_pending"] = nxt
                    request_results(cs, nxt, catch_up=not _box_sharing(workers))
                    _ask_ahead(cs, workers, nxt, int(pb.index))
            cs.request_render()
        elif index == pb.index:
            cs.request_render()
