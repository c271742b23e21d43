"""The view panel: 2D / 3D view, de-fisheye, one toggle per overlay (grouped), 3D layers and the legend."""

from __future__ import annotations

import viser

from app.server import limits as L
from app.server.scene.drawers import all_overlays, legend_html
from app.server.state import AppState
from app.server.tabs import VIEWS, ClientState

LAYERS_3D: tuple[tuple[str, str, bool], ...] = (
    ("frustum", "Camera frustum + image", True),
    ("points", "Depth point cloud", True),
    ("keypoints3d", "3D keypoints", True),
    ("object", "Object cuboid + grasp", True),
    ("robot", "Robot (recorded joints)", True),
    ("robot_pred", "Predicted pose (translucent)", True),
    ("grid", "Ground grid", True),
)


def set_view(app: AppState, cs: ClientState, view: str) -> None:
    """Switch a tab between the 2D image and the 3D scene."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; valid: {', '.join(VIEWS)}")
    cs.view = view
    fn = cs.extras.get("apply_view")
    if fn is not None:
        fn()
    cs.request_render()


def update_legend(cs: ClientState, present: set[str] | None = None) -> None:
    md = cs.handles.get("legend")
    if md is not None:
        md.content = legend_html(cs.overlays, present)


def build_overlays_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    gui = client.gui
    guard = L.guard_of(cs)
    view = guard.watch(L.VIEW.add_dropdown(gui, initial_value=cs.view), L.VIEW)
    cs.handles["view"] = view

    @view.on_update
    def _(event: viser.GuiEvent) -> None:
        if cs.updating_gui:
            return
        set_view(app, cs, view.value)

    und = guard.watch(L.UNDISTORT.add(gui, cs.undistort), L.UNDISTORT)
    cs.handles["undistort"] = und

    @und.on_update
    def _(event: viser.GuiEvent) -> None:
        cs.undistort = bool(und.value)
        cs.request_render()

    reset = guard.watch(
        gui.add_button("Reset camera", icon=viser.Icon.FOCUS_CENTERED, color="gray"), L.Button("Reset camera")
    )

    @reset.on_click
    def _(event: viser.GuiEvent) -> None:
        fn = cs.extras.get("reset_camera")
        if fn is not None:
            fn()

    toggles: dict[str, viser.GuiCheckboxHandle] = {}
    groups: dict[str, list] = {}
    for spec in all_overlays():
        groups.setdefault(spec.group, []).append(spec)
        cs.overlays.setdefault(spec.key, spec.default)
    master = bool(app.config.overlays_on)
    cs.extras["overlays_master"] = master
    all_on = guard.watch(L.ALL_OVERLAYS.add(gui, master), L.ALL_OVERLAYS)
    cs.handles["overlays_all"] = all_on
    for group, specs in groups.items():
        with gui.add_folder(group, expand_by_default=group != "Recording"):
            for spec in specs:
                flag = L.Flag(spec.label, spec.default, spec.help or None)
                cb = guard.watch(flag.add(gui, cs.overlays[spec.key]), flag)
                toggles[spec.key] = cb

                def _make(key: str, handle: viser.GuiCheckboxHandle):
                    def _cb(event: viser.GuiEvent) -> None:
                        if cs.updating_gui:
                            return
                        cs.overlays[key] = bool(handle.value)
                        update_legend(cs)
                        cs.request_render()

                    return _cb

                cb.on_update(_make(spec.key, cb))
    cs.handles["overlay_toggles"] = toggles

    @all_on.on_update
    def _(event: viser.GuiEvent) -> None:
        on = bool(all_on.value)
        cs.extras["overlays_master"] = on
        for t in toggles.values():
            t.disabled = not on
        update_legend(cs)
        cs.request_render()

    with gui.add_folder("3D layers", expand_by_default=False):
        layers: dict[str, viser.GuiCheckboxHandle] = {}
        for key, label, default in LAYERS_3D:
            cs.extras.setdefault("layers3d", {})[key] = default
            flag = L.Flag(label, default)
            cb = guard.watch(flag.add(gui), flag)
            layers[key] = cb

            def _make3(key: str, handle: viser.GuiCheckboxHandle):
                def _cb(event: viser.GuiEvent) -> None:
                    cs.extras["layers3d"][key] = bool(handle.value)
                    cs.request_render()

                return _cb

            cb.on_update(_make3(key, cb))
        cs.handles["layers3d"] = layers

    with gui.add_folder("Legend", expand_by_default=True):
        cs.handles["legend"] = gui.add_html(legend_html(cs.overlays))


def effective_overlays(cs: ClientState) -> dict[str, bool]:
    """The toggles as drawn: all off while the master switch is off."""
    if not cs.extras.get("overlays_master", True):
        return {}
    return {k: v for k, v in cs.overlays.items() if v}
