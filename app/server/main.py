"""Wiring of the dashboard: the viser server, the shared state, one set of panels and a player per tab.

Extension points (what the Labels and Scores panels use)::

    from app.server.extensions import register_panel, register_frame_listener
    register_panel("Labels", build_labels_panel, icon=viser.Icon.TAG, order=40)
    # build_labels_panel(client, app_state, client_state) adds widgets; it runs inside its own tab.
    register_frame_listener(lambda cs, frame: ...)   # after each frame a tab shows
    from app.server.scene.drawers import register_overlay   # draw onto the 2D image
    cs.extras["view2d"]  # View2D: .plane (on_click / on_drag), .root, pixel <-> world mappings

Panels register when their module is imported; this module imports every panel of the dashboard, so a
panel that does not import stops the server with its error.
"""

from __future__ import annotations

import base64
import contextlib
import io
import logging
import math
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import viser

from app.server import access
from app.server.cache import ResultCache
from app.server.extensions import frame_listeners, register_panel, registered_panels
from app.server.library import RecordingLibrary
from app.server.limits import guard_of
from app.server.panels import labels as labels_panel  # noqa: F401 - registers the Labels panel
from app.server.panels import overlays as overlays_panel
from app.server.panels import pipelines as pipelines_panel
from app.server.panels import playback as playback_panel
from app.server.panels import recordings as recordings_panel
from app.server.panels import scores as scores_panel  # noqa: F401 - registers the Scores panel
from app.server.player import Player, on_result
from app.server.scene.image2d import View2D
from app.server.scene.scene3d import Scene3D
from app.server.state import AppState, ServerConfig
from app.server.tabs import VIEW_2D, ClientState
from app.server.text import inert
from app.server.workers import WorkerPool

__all__ = ["Dashboard", "ServerConfig"]

log = logging.getLogger("handover_studio.server")

STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
BRAND_RGB = (31, 119, 180)


def _help_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    path = STATIC_DIR / "help.md"
    text = path.read_text(encoding="utf-8") if path.is_file() else "Handover Studio dashboard."
    client.gui.add_markdown(text)


register_panel("Recording", recordings_panel.build_recordings_panel, icon=viser.Icon.MOVIE, order=10)
register_panel("View", overlays_panel.build_overlays_panel, icon=viser.Icon.LAYERS_INTERSECT, order=20)
register_panel("Pipelines", pipelines_panel.build_pipelines_panel, icon=viser.Icon.CPU, order=30)
register_panel("Help", _help_panel, icon=viser.Icon.KEYBOARD, order=90)


def _logo_data_url() -> str | None:
    path = STATIC_DIR / "logo.svg"
    if not path.is_file():
        return None
    return "data:image/svg+xml;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


class Dashboard:
    """The running dashboard. ``Dashboard(config).start()``; ``url``; ``stop()``."""

    def __init__(self, config: ServerConfig, *, pipelines: dict[str, Any] | None = None) -> None:
        self.config = config
        # Who may connect (checked before viser sees a request); off loopback this holds a new token.
        self.access = access.make_policy(config.host, config.token, config.allowed_origins)
        cache = ResultCache(config.result_cache_bytes)
        library = RecordingLibrary(
            config.recordings_dir,
            frame_cache_bytes=config.frame_cache_bytes,
            recording_cache_bytes=config.recording_cache_bytes,
        )
        self.app = AppState(config=config, library=library, cache=cache)
        self.app.workers = WorkerPool(
            cache,
            models_dir=config.models_dir,
            specs=pipelines,
            on_result=lambda w, i, r: on_result(self.app, w, i),
            on_error=self._on_worker_error,
        )
        self.server: viser.ViserServer | None = None
        self._players: dict[int, Player] = {}

    # ---- lifecycle ---------------------------------------------------------------------------
    def start(self) -> Dashboard:
        # A tab closing while its player thread is sending a frame is expected, not worth a warning each time.
        warnings.filterwarnings(
            "ignore", message=r"Queued a \w+ on a closed connection", category=UserWarning
        )
        self.app.workers.warm_up()
        # viser prints its own banner whatever ``verbose`` says, with "localhost" for 0.0.0.0 and no
        # token; ``serve`` prints the addresses and the token URL instead.
        banner = io.StringIO()
        with access.guard_viser(self.access) as hook, contextlib.redirect_stdout(banner):
            server = viser.ViserServer(host=self.config.host, port=self.config.port, verbose=False)
        log.debug("viser: %s", banner.getvalue().strip())
        if hook.calls == 0:
            self.server = server
            self.stop()
            raise access.AccessHookError(
                f"viser {viser.__version__} no longer starts its websocket server through "
                "websockets.asyncio.server.serve, so the dashboard's Origin and token checks cannot be "
                "put in front of it; refusing to serve unguarded (see app/server/access.py)"
            )
        self.server = server
        self.app.server = server
        self._configure_theme(server)
        # New tabs start already facing the 2D image plane: a fit sent while the browser is still
        # setting up its own default camera can be lost, which left the first view black.
        d = View2D.fit_distance(4.0 / 3.0, 16.0 / 9.0, float(np.deg2rad(75.0)))
        server.initial_camera.up = (0.0, 0.0, 1.0)
        server.initial_camera.look_at = (0.0, 0.0, 0.0)
        server.initial_camera.position = (0.0, -d, 0.0)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        return self

    @property
    def port(self) -> int:
        assert self.server is not None
        return int(self.server.get_port())

    @property
    def token(self) -> str | None:
        """The token every page and websocket needs (None on loopback unless one was set)."""
        return self.access.token

    @property
    def url(self) -> str:
        """A URL this machine's browser can open, with ``/?token=`` when there is a token."""
        assert self.server is not None
        return access.url_for(access.local_host_for(self.config.host), self.port, self.token)

    def network_urls(self) -> list[str]:
        """URLs other machines may use: the bound address itself, or for 0.0.0.0/:: this host's names."""
        if self.access.loopback:
            return []
        host = self.config.host.strip()
        names = access.network_addresses(host) if host in access.WILDCARD_HOSTS else [host]
        return [access.url_for(n, self.port, self.token) for n in names]

    def stop(self) -> None:
        for cs in list(self.app.client_states()):
            cs.closed = True
            cs.dirty.set()
        for p in list(self._players.values()):
            p.join(2.0)
        self.app.workers.stop_all()
        if self.server is not None:
            self.server.stop()
        self.app.library.close_all()

    def serve_forever(self) -> None:
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()

    # ---- theme -------------------------------------------------------------------------------
    def _configure_theme(self, server: viser.ViserServer) -> None:
        logo = _logo_data_url()
        titlebar: Any = {
            "buttons": (),  # help lives in the Help tab (viser serves no other pages)
            "image": (
                {
                    "image_url_light": logo,
                    "image_url_dark": logo,
                    "image_alt": "Handover Studio",
                    "href": None,
                }
                if logo
                else None
            ),
        }
        server.gui.configure_theme(
            titlebar_content=titlebar,
            dark_mode=True,
            show_logo=False,
            show_share_button=False,
            brand_color=BRAND_RGB,
            control_width="large",
        )
        server.gui.main_panel.dock_right()
        server.gui.set_panel_label("Handover Studio")
        server.scene.set_up_direction("+z")

    # ---- per tab -------------------------------------------------------------------------------
    def _on_connect(self, client: viser.ClientHandle) -> None:
        app = self.app
        cs = ClientState(client_id=client.client_id, client=client)
        cs.extras["app"] = app
        # every value this tab sends is checked before viser applies it (before any control exists)
        guard_of(cs)
        with app.lock:
            app.clients[client.client_id] = cs
        try:
            self._build_client(client, cs)
        except Exception as e:
            log.exception("building the GUI of client %s failed", client.client_id)
            app.report_error("Dashboard", e, cs)
        player = Player(app, cs)
        self._players[client.client_id] = player
        player.start()

    def _build_client(self, client: viser.ClientHandle, cs: ClientState) -> None:
        app = self.app
        app.frame_listeners = frame_listeners()
        view2d = View2D(client, jpeg_quality=self.config.jpeg_quality)
        cs.extras["view2d"] = view2d
        cs.extras["scene3d"] = self._make_scene3d(client, cs)
        cs.extras["apply_view"] = lambda: self._apply_view(cs)
        cs.extras["reset_camera"] = lambda: self._reset_camera(cs)
        cs.extras["fitted_aspect"] = None

        @client.camera.on_update
        def _(camera: viser.CameraHandle) -> None:
            try:
                aspect = round(float(camera.aspect), 3)
            except (ZeroDivisionError, ValueError, TypeError, OverflowError):
                return
            if not math.isfinite(aspect) or aspect <= 0:
                return  # a tab that reports no (or a nonsensical) canvas size keeps its last fit
            if cs.view == VIEW_2D and aspect != cs.extras.get("fitted_aspect"):
                cs.extras["fitted_aspect"] = aspect
                view2d.fit_camera(aspect)

        with client.gui.add_folder("Playback", expand_by_default=True):
            playback_panel.build_playback_panel(client, app, cs)
        tabs = client.gui.add_tab_group()
        for reg in registered_panels():
            with tabs.add_tab(reg.title, reg.icon):
                try:
                    reg.builder(client, app, cs)
                except Exception as e:
                    log.exception("panel %s failed", reg.title)
                    failed = f"{reg.title} panel failed: {type(e).__name__}: {e}"
                    client.gui.add_markdown(f"*{inert(failed)}*")
        self._apply_view(cs)
        first = self._initial_recording()
        if first is not None:
            recordings_panel.open_recording(app, cs, first)

    def _initial_recording(self) -> str | None:
        if self.config.initial_recording:
            return self.config.initial_recording
        entries = self.app.library.list()
        return entries[0].name if entries else None

    def _make_scene3d(self, client: viser.ClientHandle, cs: ClientState) -> Scene3D:
        return Scene3D(client, self.app, cs)

    def _apply_view(self, cs: ClientState) -> None:
        view2d: View2D = cs.extras["view2d"]
        scene3d = cs.extras.get("scene3d")
        is2d = cs.view == VIEW_2D
        with cs.client.atomic():
            view2d.visible = is2d
            if scene3d is not None:
                scene3d.visible = not is2d
        self._reset_camera(cs)
        vd = cs.handles.get("view")
        if vd is not None and vd.value != cs.view:
            with cs.gui_writes():
                vd.value = cs.view

    def _reset_camera(self, cs: ClientState) -> None:
        if cs.view == VIEW_2D:
            cs.extras["view2d"].fit_camera()
        else:
            scene3d = cs.extras.get("scene3d")
            if scene3d is not None:
                scene3d.reset_camera()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        app = self.app
        with app.lock:
            cs = app.clients.pop(client.client_id, None)
        if cs is None:
            return
        cs.closed = True
        cs.dirty.set()
        player = self._players.pop(client.client_id, None)
        if player is not None:
            player.join(2.0)
        pipelines_panel.unsubscribe_all(app, cs)
        app.library.release(cs.recording)
        cs.recording = None

    def _on_worker_error(self, worker: Any, error: BaseException) -> None:
        msg = worker.errors[-1] if worker.errors else str(error)
        self.app.errors.append(msg)
        for cs in self.app.client_states():
            if worker in pipelines_panel.active_workers(cs).values():
                cs.notify(f"{worker.spec.title} error", msg)


@recordings_panel.on_recording_opened
def _after_open(cs: ClientState) -> None:
    """A tab switched recordings: playback ranges, pipelines and the 3D scene follow."""
    app: AppState | None = cs.extras.get("app")
    playback_panel.refresh_ranges(cs)
    scene3d = cs.extras.get("scene3d")
    if scene3d is not None:
        scene3d.set_recording(cs.recording)
    if app is not None:
        pipelines_panel.subscribe_pipelines(app, cs)
