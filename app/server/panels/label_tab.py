"""The labelling state of one browser tab: its store, track, drag and handles, and every edit.

The Labels panel (:mod:`app.server.panels.labels`) builds the widgets and calls these methods. Boxes
are drawn into the frame by the ``labels`` overlay (:mod:`app.server.scene.labels`), which
:meth:`LabelTab.overlay_boxes` feeds; an edit asks the tab's player to redraw the frame. The handles
are small scene nodes on the image plane with drag callbacks. Pointer positions become image pixels
through a ray cast onto the image plane (:mod:`app.labels.geometry`), exact at any window size.
"""

from __future__ import annotations

import io
import logging
import threading
import time
import uuid
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.labels.boxes import FrameLabel, LabelError
from app.labels.geometry import box_from_corners, drag_handle, handle_points, intersect_plane
from app.labels.store import LabelStore, default_author
from app.server import limits as L
from app.server.panels.overlays import effective_overlays
from app.server.scene.labels import LabelBox
from app.server.state import AppState
from app.server.tabs import ClientState
from app.server.text import inert

log = logging.getLogger("handover_studio.labels")

HANDLE_PX = 9.0  # handle size in image pixels
LIFT = -0.002  # plane-local z of the label nodes: a hair in front of the image, towards the camera

_STORES: dict[str, LabelStore] = {}
_STORES_LOCK = threading.Lock()


def store_for(app: AppState, cs: ClientState) -> LabelStore:
    """This tab's store (its own author and undo session) on the recordings folder's database."""
    st: LabelStore | None = cs.extras.get("label_store")
    if st is None:
        folder = Path(app.config.recordings_dir)
        st = LabelStore(
            folder,
            author=f"{default_author()}@tab{cs.client_id}",
            session=f"tab{cs.client_id}-{uuid.uuid4().hex[:6]}",
        )
        cs.extras["label_store"] = st
    return st


def recording_key(app: AppState, cs: ClientState) -> str | None:
    rec = cs.recording
    if rec is None:
        return None
    try:
        return Path(rec.path).resolve().relative_to(Path(app.config.recordings_dir).resolve()).as_posix()
    except ValueError:
        return Path(rec.path).name


class LabelTab:
    """The labelling state of one browser tab."""

    def __init__(self, client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
        self.client = client
        self.app = app
        self.cs = cs
        self.store = store_for(app, cs)
        self.track_id = 1
        self.armed_new = False  # N pressed: the next plain drag draws a new track
        self.drag: dict[str, Any] = {}
        self.handles: dict[str, Any] = {}
        self._nodes_lock = threading.Lock()
        self.gui: dict[str, Any] = {}
        self.busy = threading.Lock()
        self.drawn: tuple[Any, ...] = ()  # (recording, revision, track) the overlay last drew
        self.requested: tuple[Any, ...] = ()
        self.shown: tuple[Any, ...] = ()
        self.last_rev = -1
        self._unsub = self.store.subscribe(self._on_store_change)

    # --- state --------------------------------------------------------------------------------------
    @property
    def view2d(self) -> Any:
        return self.cs.extras.get("view2d")

    @property
    def rec(self) -> str | None:
        return recording_key(self.app, self.cs)

    @property
    def frame(self) -> int:
        if self.cs.shown_index >= 0:
            return int(self.cs.shown_index)
        pb = self.cs.playback
        return int(pb.index) if pb is not None else 0

    @property
    def image_size(self) -> tuple[int, int]:
        v = self.view2d
        disp = getattr(v, "display", None)
        if disp is not None and disp.camera is not None and not disp.undistorted:
            return (int(disp.camera.width), int(disp.camera.height))
        if disp is not None:
            h, w = disp.image.shape[:2]
            return (int(w), int(h))
        return tuple(v.size) if v is not None else (0, 0)  # type: ignore[return-value]

    def label(self) -> FrameLabel | None:
        rec = self.rec
        return None if rec is None else self.store.label_at(rec, self.track_id, self.frame)

    # --- mapping ------------------------------------------------------------------------------------
    def _plane(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.view2d
        p = v.pixel_to_world(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
        return p[0], np.cross(p[1] - p[0], p[2] - p[0])

    def world_to_pixel(self, xyz: Any) -> np.ndarray:
        """A drag position (world) to a frame pixel, re-cast from the camera onto the image plane."""
        p = np.asarray(xyz, dtype=np.float64).reshape(3)
        try:
            cam = np.asarray(self.client.camera.position, dtype=np.float64)
            origin, normal = self._plane()
            d = p - cam
            hit = intersect_plane(cam, d / np.linalg.norm(d), origin, normal)
            if hit is not None:
                p = hit
        except Exception:  # noqa: BLE001 - no camera yet: the point is on the plane already
            pass
        return self.view2d.world_to_frame_pixel(p)[0]

    def pixel_to_local(self, uv: np.ndarray) -> np.ndarray:
        v = self.view2d
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        disp = v.display.to_display(uv) if v.display is not None else uv
        out = v.pixel_to_local(disp)
        out[:, 2] = LIFT
        return out

    # --- drawing the nodes ----------------------------------------------------------------------------
    def _ensure_nodes(self) -> bool:
        v = self.view2d
        if v is None or v.plane is None or v.size == (0, 0):
            return False
        with self._nodes_lock:  # the render thread and GUI callbacks both get here
            if not self.handles:
                size = HANDLE_PX / max(v.size[1], 1)
                handles: dict[str, Any] = {}
                for name in ("tl", "tr", "br", "bl", "center"):
                    h = self.client.scene.add_box(
                        f"/view2d/labels/handle_{name}",
                        color=(255, 255, 255) if name != "center" else (90, 160, 255),
                        dimensions=(size, size, size * 0.3),
                        cast_shadow=False,
                        receive_shadow=False,
                        visible=False,
                    )
                    self._bind_handle(h, name)
                    handles[name] = h
                self.handles = handles  # all five at once: a reader never sees a partial set
        return True

    def _overlay_on(self) -> bool:
        return bool(effective_overlays(self.cs).get("labels"))

    def _place_handles(self, box: Any) -> None:
        for name, (px, py) in handle_points(box).items():
            self.handles[name].position = tuple(self.pixel_to_local(np.array([[px, py]]))[0])
            self.handles[name].visible = True

    def refresh(self, *, force: bool = False, from_render: bool = False) -> None:
        """Bring this tab up to date: handles on the current box, a redraw when labels changed.

        The boxes themselves are drawn into the frame by the ``labels`` overlay (:func:`draw_labels`);
        ``from_render``: called by the frame listener, for the frame being sent.
        """
        rec = self.rec
        if rec is None or not self._ensure_nodes():
            self._status()
            return
        frame = self.frame
        rev = self.store.revision(rec)
        content = (rec, rev, self.track_id)
        sig = (*content, self.view2d.size, frame)
        if sig != self.shown or force:
            self.shown = sig
            cur = self.store.label_at(rec, self.track_id, frame)
            with self.client.atomic():
                if cur is not None and cur.box_xywh is not None and not self.drag:
                    self._place_handles(cur.box_xywh)
                elif not self.drag:
                    for h in self.handles.values():
                        h.visible = False
        # The frame on screen must show this revision: redraw when the overlay drew an older one
        # (also when the frame being sent right now was drawn just before an edit committed).
        stale = self.drawn != content and self.requested != (content, self.drawn)
        if (stale or force) and self.view2d.display is not None and self._overlay_on():
            self.requested = (content, self.drawn)  # once per (wanted, drawn): no render loop
            self.cs.request_render()
        self.last_rev = rev
        self._status()

    def _status(self) -> None:
        md = self.gui.get("status")
        if md is None:
            return
        rec = self.rec
        if rec is None:
            md.content = "_Open a recording to label it._"
            return
        lab = self.label()
        if lab is None:
            state = "no box (shift-drag on the image to draw one)"
        elif lab.absent:
            state = "**absent**" + (" (key)" if lab.keyframe else "")
        else:
            x, y, w, h = lab.box_xywh or (0, 0, 0, 0)
            kind = "keyframe" if lab.keyframe else "interpolated"
            state = f"{kind}{', machine-made' if lab.machine else ''}, {lab.cover}/8 visible · `{x:g}, {y:g}, {w:g}, {h:g}`"
        tracks = self.store.tracks(rec)
        name = next((t.label for t in tracks if t.track_id == self.track_id), "")
        named = f" ({inert(name, 80)})" if name else ""
        md.content = f"Frame **{self.frame}** · track **{self.track_id}**{named} of {len(tracks)} · {state}"
        self._sync_gui(lab, tracks)

    def _sync_gui(self, lab: FrameLabel | None, tracks: list[Any]) -> None:
        with self.cs.gui_writes():
            tr = self.gui.get("track")
            opts = tuple(str(t.track_id) for t in tracks) or ("1",)
            if tr is not None:
                if tuple(tr.options) != opts:
                    tr.options = opts
                if tr.value != str(self.track_id) and str(self.track_id) in opts:
                    tr.value = str(self.track_id)
            cover = self.gui.get("cover")
            if cover is not None and lab is not None and not lab.absent and cover.value != lab.cover:
                cover.value = lab.cover
            absent = self.gui.get("absent")
            if absent is not None:
                absent.value = bool(lab is not None and lab.absent)

    # --- store events ----------------------------------------------------------------------------
    def _on_store_change(self, recording: str, rev: int) -> None:
        if self.cs.closed:
            self._unsub()
            return
        if recording == self.rec:
            try:
                self.refresh()
            except Exception as e:  # noqa: BLE001 - a tab that went away
                log.warning("label refresh failed: %s", e)

    # --- edits -------------------------------------------------------------------------------------
    def _stamp_author(self) -> None:
        """Edits are written with the name in the Scores panel's Rater field, when it has one."""
        scores = self.cs.extras.get("scores")
        field = getattr(scores, "gui", {}).get("rater") if scores is not None else None
        name = str(getattr(field, "value", "") or "").strip()
        if name:
            self.store.author = name

    def _edit(self, what: str, fn: Any) -> Any:
        rec = self.rec
        if rec is None:
            self.cs.notify("Labels", "open a recording first", color="yellow")
            return None
        self._stamp_author()
        try:
            out = fn(rec)
        except LabelError as e:
            self.cs.notify(f"Labels: {what}", str(e), color="yellow")
            return None
        except Exception as e:
            self.app.report_error(f"Labels: {what}", e, self.cs)
            return None
        self.refresh()
        return out

    def set_box(self, box: tuple[float, float, float, float], *, new_track: bool = False) -> None:
        def do(rec: str) -> None:
            if new_track:
                self.track_id = self.store.add_track(rec, "object")
            self.store.set_box(rec, self.track_id, self.frame, box)

        self._edit("draw box", do)

    def keyframe(self) -> None:
        self._edit("keyframe", lambda rec: self.store.make_keyframe(rec, self.track_id, self.frame))

    def toggle_absent(self) -> None:
        lab = self.label()
        absent = not (lab is not None and lab.absent)
        self._edit("absent", lambda rec: self.store.mark_absent(rec, self.track_id, self.frame, absent))

    def set_cover(self, cover: int) -> None:
        lab = self.label()
        if lab is None or lab.absent or lab.cover == cover:
            return
        self._edit("occluded", lambda rec: self.store.set_cover(rec, self.track_id, self.frame, cover))

    def delete_key(self) -> None:
        self._edit("delete", lambda rec: self.store.delete_key(rec, self.track_id, self.frame))

    def delete_track(self) -> None:
        self._edit("delete track", lambda rec: self.store.delete_track(rec, self.track_id))

    def copy_forward(self, n: int) -> None:
        """Copy this frame's label onto the next ``n`` frames (at most to the recording's last frame)."""
        try:
            n = L.COPY_FORWARD.check(n)
        except L.GuiValueError as e:
            self.cs.notify("Refused", str(e), color="yellow")
            return
        shared = self.cs.recording
        left = (shared.n_frames - 1 - self.frame) if shared is not None else 0
        if left <= 0:
            self.cs.notify("Labels: copy forward", "this is the recording's last frame", color="yellow")
            return
        n = min(n, left)
        self._edit("copy forward", lambda rec: self.store.copy_forward(rec, self.track_id, self.frame, n))

    def accept(self) -> None:
        n = self._edit("accept", lambda rec: self.store.accept(rec, self.track_id))
        if n is not None:
            self.cs.notify("Labels", f"accepted {n} machine-made keys", color="green", seconds=3)

    def undo(self) -> None:
        if self._edit("undo", lambda rec: self.store.undo(rec)) is None:
            self.refresh()

    def redo(self) -> None:
        self._edit("redo", lambda rec: self.store.redo(rec))

    def new_track(self) -> None:
        self.armed_new = True
        self.cs.notify("Labels", "drag on the image to draw the new track's box", color="blue", seconds=3)

    # --- the labels overlay --------------------------------------------------------------------------
    def overlay_boxes(
        self, frame_index: int
    ) -> tuple[list[LabelBox], tuple[float, float, float, float] | None]:
        """What the ``labels`` overlay draws on ``frame_index``: every track's box (the one being dragged
        where it is now), and the rubber band of a box being drawn. Notes the revision it drew."""
        rec = self.rec
        boxes: list[LabelBox] = []
        if rec is not None:
            self.drawn = (rec, self.store.revision(rec), self.track_id)
            for t in self.store.tracks(rec):
                lab = self.store.label_at(rec, t.track_id, frame_index)
                if lab is None or lab.box_xywh is None:
                    continue
                current = t.track_id == self.track_id
                live = self.drag.get("live") if self.drag.get("kind") == "handle" and current else None
                box = tuple(float(v) for v in (live or lab.box_xywh))
                boxes.append(LabelBox(box, t.track_id, current, lab.keyframe, lab.machine, lab.cover))  # type: ignore[arg-type]
        rubber = self.drag.get("rubber") if self.drag.get("kind") == "draw" else None
        return boxes, rubber

    # --- propagation ------------------------------------------------------------------------------
    def propagate(self) -> None:
        """Propagate this track over the panel's span and direction, on a thread (one at a time per tab)."""
        rec, shared = self.rec, self.cs.recording
        if rec is None or shared is None:
            return
        if not self.busy.acquire(blocking=False):
            self.cs.notify("Labels", "a propagation is already running in this tab", color="yellow")
            return
        self._stamp_author()
        span = L.checked(self.cs, self.gui["span"])
        direction = L.checked(self.cs, self.gui["direction"])
        backend = L.checked(self.cs, self.gui["backend"])
        if span is None or direction is None or backend is None:
            self.busy.release()
            return
        backward = direction == "backward"
        start = self.frame
        stop = max(start - span, 0) if backward else min(start + span, shared.n_frames - 1)
        bar = self.gui["progress"]
        bar.visible = True
        bar.value = 0.0

        threading.Thread(
            target=self._propagate_job,
            args=(rec, shared, start, stop, backend),
            name=f"propagate-tab{self.cs.client_id}",
            daemon=True,
        ).start()

    def _propagate_job(self, rec: str, shared: Any, start: int, stop: int, backend: str) -> None:
        """The propagation thread: runs the tracker from ``start`` to ``stop``, moves the progress bar,
        says how far it got; stops early when the tab closes."""
        from app.labels.propagation import propagate

        bar = self.gui["progress"]
        last = [0.0]

        def progress(done: int, total: int) -> bool:
            now = time.perf_counter()
            if now - last[0] > 0.1 or done == total:
                last[0] = now
                bar.value = 100.0 * done / max(total, 1)
            return not self.cs.closed

        try:
            res = propagate(
                self.store,
                rec,
                self.track_id,
                shared.frame,
                start,
                stop,
                backend=backend,
                progress=progress,
                models_dir_path=self.app.config.models_dir
                if hasattr(self.app.config, "models_dir")
                else None,
            )
            self.cs.notify(
                "Propagation",
                f"{len(res.keys)} frames ({res.reason}) to frame {res.reached} in {res.seconds:.1f} s ({res.fps:.0f} fps)",
                color="green" if res.reason == "done" else "yellow",
                seconds=5,
            )
        except LabelError as e:
            self.cs.notify("Propagation", str(e), color="yellow")
        except Exception as e:
            self.app.report_error("Propagation", e, self.cs)
        finally:
            bar.visible = False
            self.busy.release()
            self.refresh()

    # --- export -------------------------------------------------------------------------------------
    def export_bytes(self, fmt: str) -> tuple[str, bytes]:
        import tempfile

        from app.labels.formats import RecordingInfo, export_labels
        from app.labels.io import tracks_from_store

        rec, shared = self.rec, self.cs.recording
        if rec is None or shared is None:
            raise LabelError("open a recording first")
        tracks = tracks_from_store(self.store, rec)
        if not tracks:
            raise LabelError(f"no labels for {rec} yet")
        w, h = self.image_size
        info = RecordingInfo(Path(rec).name, shared.n_frames, w, h, shared.timeline_ns)
        stem = Path(rec).stem
        with tempfile.TemporaryDirectory() as tmp:
            target = {
                "coco": Path(tmp) / f"{stem}.coco.json",
                "cvat": Path(tmp) / f"{stem}.cvat.xml",
                "mcap": Path(tmp) / f"{stem}.labels.mcap",
            }.get(fmt, Path(tmp) / f"{stem}_{fmt}")
            paths = export_labels(fmt, tracks, info, target)
            if len(paths) == 1:
                return paths[0].name, paths[0].read_bytes()
            buf = io.BytesIO()
            with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
                for p in paths:
                    z.write(p, f"{stem}/{p.name}")
            return f"{stem}_{fmt}.zip", buf.getvalue()

    # --- pointer -------------------------------------------------------------------------------------
    def bind_plane(self, plane: Any) -> None:
        """Drawing on the image plane: shift-drag always, a plain drag after N."""

        async def draw(event: Any) -> None:
            self._draw_event(event, new_track=False)

        async def draw_plain(event: Any) -> None:
            if self.armed_new or self.drag.get("kind") == "draw":
                self._draw_event(event, new_track=True)

        plane.on_drag("left", modifier="shift")(draw)
        plane.on_drag("left")(draw_plain)
        self.shown = ()

    def _draw_event(self, event: Any, *, new_track: bool) -> None:
        if not _finite_drag(event):
            self.drag = {}
            self.cs.notify("Refused", "a drag with a position that is not a finite number", color="yellow")
            return
        if event.phase == "start":
            self.drag = {"kind": "draw", "p0": self.world_to_pixel(event.start_position), "new": new_track}
            return
        if self.drag.get("kind") != "draw":
            return
        p1 = self.world_to_pixel(event.end_position)
        box = box_from_corners(self.drag["p0"], p1, self.image_size)
        if event.phase == "update":
            if box is not None:
                self.drag["rubber"] = box
                self.cs.request_render()
            return
        # end
        new = bool(self.drag.get("new"))
        self.drag = {}
        self.armed_new = False
        if box is None:
            self.cs.request_render()
        else:
            self.set_box(box, new_track=new)

    def _bind_handle(self, handle: Any, name: str) -> None:
        async def on_drag(event: Any) -> None:
            if not _finite_drag(event):
                self.drag = {}
                self.cs.notify(
                    "Refused", "a drag with a position that is not a finite number", color="yellow"
                )
                return
            lab = self.label()
            if event.phase == "start":
                if lab is None or lab.box_xywh is None:
                    return
                p = self.world_to_pixel(event.start_position)
                corner = handle_points(lab.box_xywh)[name]
                self.drag = {
                    "kind": "handle",
                    "box": lab.box_xywh,
                    "offset": (p[0] - corner[0], p[1] - corner[1]),
                }
                return
            if self.drag.get("kind") != "handle":
                return
            p1 = self.world_to_pixel(event.end_position)
            box = drag_handle(self.drag["box"], name, p1, self.image_size, grab_offset=self.drag["offset"])
            if event.phase == "update":
                if box is not None:
                    self.drag["live"] = box
                    self._place_handles(box)
                    self.cs.request_render()
                return
            self.drag = {}
            if box is not None:
                self.set_box(box)
            else:
                self.refresh(force=True)

        handle.on_drag("left")(on_drag)


def _finite_drag(event: Any) -> bool:
    """Both of a drag event's positions are three finite numbers."""
    try:
        pts = np.asarray([event.start_position, event.end_position], dtype=np.float64)
    except (TypeError, ValueError):
        return False
    return pts.shape == (2, 3) and bool(np.isfinite(pts).all())
