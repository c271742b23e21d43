"""Helpers for the dashboard tests: a tiny recording written with the real writer, and a minimal
viser protocol client that connects to a running dashboard over its websocket and decodes what the
server sends (so server-side tests assert on the messages a browser would receive)."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, cast

import cv2
import msgspec
import numpy as np
import viser
import websockets
from websockets.typing import Subprotocol

from app import constants as C
from app.server.browser import decode_window
from pipelines.common.types import BLAZEPOSE_33, CameraModel, JointState, Keypoints


def frame_image(i: int, width: int = 640, height: int = 480) -> np.ndarray:
    """A synthetic RGB frame: a gradient, a moving disc and the frame number (so frames differ)."""
    x = np.linspace(0, 255, width, dtype=np.float32)[None, :]
    y = np.linspace(0, 255, height, dtype=np.float32)[:, None]
    img = np.zeros((height, width, 3), np.uint8)
    img[..., 0] = (0.6 * x + 0.2 * y).astype(np.uint8)
    img[..., 1] = (0.3 * y + 40).astype(np.uint8)
    img[..., 2] = (200 - 0.4 * x).clip(0, 255).astype(np.uint8)
    cx = int(width * (0.2 + 0.6 * ((i * 7) % 100) / 100))
    cv2.circle(img, (cx, height // 2), max(height // 10, 4), (255, 230, 40), -1)
    cv2.putText(
        img, f"{i:04d}", (20, height - 20), cv2.FONT_HERSHEY_SIMPLEX, height / 300, (255, 255, 255), 2
    )
    return img


def gt_box(i: int, width: int = 640, height: int = 480) -> list[float]:
    cx = width * (0.2 + 0.6 * ((i * 7) % 100) / 100)
    r = max(height // 10, 4)
    return [cx - r, height / 2 - r, 2.0 * r, 2.0 * r]


def write_recording(
    path: Path,
    *,
    frames: int = 30,
    width: int = 640,
    height: int = 480,
    fps: float = 30.0,
    with_images: bool = True,
    with_depth: bool = True,
) -> Path:
    """A small recording with colour, camera info, depth, joints, keypoints and a ground-truth box."""
    from app.recording import RecordingWriter

    K = np.array([[width * 0.8, 0, width / 2], [0, width * 0.8, height / 2], [0, 0, 1.0]])
    cam = CameraModel(width, height, K, np.zeros(5), "plumb_bob", "camera_color_optical_frame")
    t0 = 1_700_000_000_000_000_000
    names = tuple(BLAZEPOSE_33)
    with RecordingWriter(path) as w:
        for i in range(frames):
            t = t0 + int(round(i * 1e9 / fps))
            if with_images:
                w.write_compressed_image(
                    C.TOPIC_COLOR, t, frame_image(i, width, height), frame_id=cam.frame_id
                )
                w.write_camera_info(C.TOPIC_COLOR_INFO, t, cam)
            if with_depth:
                depth = np.full((height, width), 1.5, np.float32)
                w.write_depth_mm(C.TOPIC_DEPTH, t, depth, frame_id=cam.frame_id)
                w.write_camera_info(C.TOPIC_DEPTH_INFO, t, cam)
            w.write_joint_state(
                C.TOPIC_JOINTS, t, JointState(("joint_a", "joint_b"), np.array([0.1 * i, -0.1 * i]))
            )
            xy = np.stack([np.linspace(200, 440, len(names)), np.linspace(100, 400, len(names))], 1)
            w.write_keypoints(C.TOPIC_KEYPOINTS, t, Keypoints(names, xy, np.ones(len(names))))
            w.write_json(
                C.TOPIC_GT_BOX,
                t,
                C.SCHEMA_GT_BOX,
                {"box_xywh": gt_box(i, width, height), "absent": False, "cover": 8, "visible_fraction": 1.0},
            )
    return path


# --------------------------------------------------------------------------------------------------
# A minimal viser client
# --------------------------------------------------------------------------------------------------


class ViserTestClient:
    """Connects to ``ws://127.0.0.1:PORT`` like a browser tab and records every message it receives."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.messages: list[tuple[float, dict[str, Any]]] = []
        self.gui: dict[str, dict[str, Any]] = {}  # uuid -> latest props/value
        self._lock = threading.Lock()
        self._loop = asyncio.new_event_loop()
        self._ws: Any = None
        self._ready = threading.Event()
        self.stalled = False
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True)
        self._thread.start()
        asyncio.run_coroutine_threadsafe(self._connect(), self._loop).result(10)

    async def _connect(self) -> None:
        self._ws = await websockets.connect(
            f"ws://127.0.0.1:{self.port}",
            subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
            max_size=None,
            max_queue=1,  # like a browser that does not read ahead: back-pressure reaches the server
        )
        self._loop.create_task(self._recv())
        # viser counts a tab as connected once its first camera message arrives.
        from viser import _messages

        cam = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0),
            position=(0.0, 0.0, 3.0),
            fov=0.9,
            near=0.01,
            far=1000.0,
            image_height=720,
            image_width=1024,
            look_at=(0.0, 0.0, 0.0),
            up_direction=(0.0, 1.0, 0.0),
        )
        await self._ws.send(msgspec.msgpack.encode(cam.as_serializable_dict()))

    async def _recv(self) -> None:
        try:
            async for raw in self._ws:
                while self.stalled:  # a browser that stopped reading (busy tab, slow link)
                    await asyncio.sleep(0.01)
                if isinstance(raw, str):
                    continue
                now = time.monotonic()
                for m in decode_window(raw):
                    with self._lock:
                        self.messages.append((now, m))
                        self._track_gui(m)
        except websockets.ConnectionClosed:
            pass

    def _track_gui(self, m: dict[str, Any]) -> None:
        t = m.get("type", "")
        if t.startswith("Gui") and t.endswith("Message") and "uuid" in m and "props" in m:
            self.gui[m["uuid"]] = {"type": t, **m.get("props", {}), "value": m.get("value")}
        elif t == "GuiUpdateMessage" and m.get("uuid") in self.gui:
            self.gui[m["uuid"]].update(m.get("updates", {}))
        elif t == "GuiRemoveMessage":
            self.gui.pop(cast(str, m.get("uuid")), None)
        elif t == "RegisterCommandMessage":
            self.gui[m["uuid"]] = {"type": t, **m.get("props", {})}

    # ---- queries -----------------------------------------------------------------------------
    def of_type(self, type_name: str) -> list[dict[str, Any]]:
        with self._lock:
            return [m for _, m in self.messages if m.get("type") == type_name]

    def find(self, label: str, type_name: str | None = None, timeout: float = 10.0) -> str:
        """The uuid of the GUI element labelled ``label``, waiting up to ``timeout`` s for it to arrive.

        The server may have built an element before its message reaches this client (a browser,
        too, only shows it once it arrives), so an element not here yet is waited for.
        """
        deadline = time.monotonic() + timeout
        while True:
            with self._lock:
                for uuid, g in self.gui.items():
                    if g.get("label") == label and (type_name is None or g["type"] == type_name):
                        return uuid
            if time.monotonic() >= deadline:
                raise KeyError(f"no GUI element labelled {label!r} after {timeout} s")
            time.sleep(0.02)

    def value(self, label: str, type_name: str | None = None) -> Any:
        uuid = self.find(label, type_name)
        with self._lock:
            return self.gui[uuid].get("value")

    def markdowns(self) -> list[str]:
        with self._lock:
            return [
                g.get("_markdown", g.get("content", ""))
                for g in self.gui.values()
                if g["type"] == "GuiMarkdownMessage"
            ]

    def image_updates(self, name: str = "/view2d/image") -> list[tuple[float, bytes]]:
        """(receive time, JPEG bytes) of every image sent for scene node ``name``."""
        out = []
        with self._lock:
            for t, m in self.messages:
                if m.get("type") == "ImageMessage" and m.get("name") == name:
                    out.append((t, m["props"]["_data"]))
                elif m.get("type") == "SceneNodeUpdateMessage" and m.get("name") == name:
                    data = m.get("updates", {}).get("_data")
                    if data is not None:
                        out.append((t, data))
        return out

    def latest_image(self, name: str = "/view2d/image") -> np.ndarray | None:
        ups = self.image_updates(name)
        if not ups:
            return None
        bgr = cv2.imdecode(np.frombuffer(ups[-1][1], np.uint8), cv2.IMREAD_COLOR)
        return None if bgr is None else bgr[:, :, ::-1]

    def wait_for(self, predicate: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                out = predicate()
            except KeyError:
                out = None
            if out:
                return out
            time.sleep(0.02)
        raise TimeoutError(f"timed out after {timeout} s waiting for {what}")

    # ---- sending, as a browser does ------------------------------------------------------------
    def _send(self, message: Any) -> None:
        payload = msgspec.msgpack.encode(message.as_serializable_dict())
        asyncio.run_coroutine_threadsafe(self._ws.send(payload), self._loop).result(5)

    def set_value(self, label: str, value: Any, type_name: str | None = None) -> None:
        from viser import _messages

        uuid = self.find(label, type_name)
        with self._lock:
            self.gui[uuid]["value"] = value  # a browser shows what it sent; the server does not echo it
        self._send(_messages.GuiUpdateMessage(uuid, {"value": value}))

    def click(self, label: str, value: Any = True) -> None:
        """Press a button (or a button group's option ``value``)."""
        from viser import _messages

        self._send(_messages.GuiUpdateMessage(self.find(label), {"value": value}))

    def trigger(self, command_label: str) -> None:
        from viser import _messages

        self._send(_messages.CommandTriggerMessage(self.find(command_label, "RegisterCommandMessage")))

    def close(self) -> None:
        if self._ws is not None:
            asyncio.run_coroutine_threadsafe(self._ws.close(), self._loop).result(5)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5)


def labels_tab_ready(dash: Any) -> Any:
    """``(client state, labels tab)`` of a dashboard's first tab whose Labels panel is ready to draw on
    (image plane, recording, its five box handles), else None. The panel creates the handles on the first
    frame sent, one by one and without a lock (a refresh meanwhile can see some missing)."""
    for cs in dash.app.client_states():
        tab = cs.extras.get("labels")
        if tab is None or tab.view2d is None or tab.view2d.plane is None or not tab.rec:
            continue
        if len(tab.handles) == 5 and cs.shown_index >= 0:
            return cs, tab
    return None


@contextmanager
def dashboard_playing_pipelines(tmp_path: Path, specs: dict[str, Any]) -> Iterator[tuple[Any, Any, Any]]:
    """A dashboard on a 300-frame recording with ``specs`` as its pipelines, one client connected, its
    first frame shown and every pipeline imported: ``(dashboard, client, the client's state)``."""
    from app.server.main import Dashboard
    from app.server.state import ServerConfig

    root = tmp_path / "recordings"
    write_recording(root / "sample.mcap", frames=300, width=160, height=120, with_depth=False)
    d = Dashboard(ServerConfig(recordings_dir=root, port=0), pipelines=specs).start()
    c = ViserTestClient(d.port)
    try:
        c.wait_for(lambda: c.image_updates(), what="the first frame")
        c.wait_for(lambda: all(d.app.workers.known(n) for n in specs), what="imports")
        yield d, c, next(iter(d.app.clients.values()))
    finally:
        c.close()
        d.stop()
