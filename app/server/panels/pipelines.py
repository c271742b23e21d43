"""The pipelines panel: each pipeline on/off, its backends and parameters, a re-run of the current frame,
and the per-stage latency plot.

A pipeline whose runner is not importable (not written yet, or a missing optional dependency) shows
as "not available" with the reason, and the rest of the dashboard works without it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from app.server import limits as L
from app.server.state import AppState
from app.server.tabs import ClientState
from app.server.text import inert, plain
from app.server.workers import ParamSpec, PipelineWorker, WorkerPool

STAGE_COLORS = (
    "#4dabf7",
    "#ff922b",
    "#51cf66",
    "#f06595",
    "#cc5de8",
    "#ffd43b",
    "#20c997",
    "#ff6b6b",
    "#adb5bd",
)


def subscribe_pipelines(app: AppState, cs: ClientState) -> None:
    """(Re)attach this tab to the workers of its recording and its pipeline settings."""
    pool: WorkerPool = app.workers
    current: dict[str, PipelineWorker] = cs.extras.setdefault("workers", {})
    # the box sources (the tracker) first: the pose worker takes the tracker's box when both run
    for name in sorted(pool.specs, key=lambda n: bool(pool.specs[n].object_box_from)):
        want = cs.recording is not None and cs.pipelines_on.get(name, False)
        old = current.get(name)
        if want:
            assert cs.recording is not None
            params = cs.pipeline_params.get(name, {})
            source = current.get(pool.specs[name].object_box_from)
            if (
                old is not None
                and old.recording is cs.recording
                and old.params == params
                and old.box_source is source
            ):
                continue
            pool.unsubscribe(cs.client_id, old)
            current[name] = pool.subscribe(cs.client_id, cs.recording, name, params, box_source=source)
        elif old is not None:
            pool.unsubscribe(cs.client_id, old)
            del current[name]
    cs.request_render()


def unsubscribe_all(app: AppState, cs: ClientState) -> None:
    for w in list(cs.extras.get("workers", {}).values()):
        app.workers.unsubscribe(cs.client_id, w)
    cs.extras["workers"] = {}


def active_workers(cs: ClientState) -> dict[str, PipelineWorker]:
    return dict(cs.extras.get("workers", {}))


def set_pipeline(app: AppState, cs: ClientState, name: str, on: bool) -> None:
    cs.pipelines_on[name] = bool(on)
    box = cs.handles.get(f"pipeline_{name}_on")
    if box is not None and bool(box.value) != bool(on):
        with cs.gui_writes():
            box.value = bool(on)
    subscribe_pipelines(app, cs)


def rerun_current(app: AppState, cs: ClientState) -> None:
    if cs.playback is None:
        return
    for w in active_workers(cs).values():
        w.rerun(cs.client_id, cs.playback.index)
    cs.request_render()


def _param_widget(gui: viser.GuiApi, p: ParamSpec) -> tuple[Any, L.Spec]:
    """One parameter's control, built from its spec (the same spec checks what the tab sends)."""
    spec = L.pipeline_param(p.kind, p.name, p.default, p.choices)
    hint = plain(p.help) if p.help else None
    if isinstance(spec, L.Choice):
        return spec.add_dropdown(gui, hint=hint), spec
    if isinstance(spec, L.Number | L.Flag | L.Text):
        return spec.add(gui, hint=hint), spec
    raise AssertionError(f"no control for {spec!r}")


def _build_pipeline_controls(
    app: AppState, cs: ClientState, name: str, folder: Any, reason: str | None
) -> None:
    """Fill one pipeline's folder once its runner's import finished (runs on the import thread)."""
    if cs.closed:
        return
    gui = cs.client.gui
    pool: WorkerPool = app.workers
    on = cs.handles[f"pipeline_{name}_on"]
    status = cs.handles[f"pipeline_{name}_status"]
    if reason is not None:
        short = reason.split("(", 1)[-1].rstrip(")") if "(" in reason else reason
        status.content = f"_not available:_ {inert(short)}"
        on.disabled = True
        return
    status.content = "_off_"
    on.disabled = False
    params = pool.params(name)
    cs.pipeline_params.setdefault(name, {p.name: p.default for p in params})
    if not params:
        return
    guard = L.guard_of(cs)
    with folder, gui.add_folder("Backends & parameters", expand_by_default=False):
        widgets = {}
        for p in params:
            w, spec = _param_widget(gui, p)
            guard.watch(w, spec)
            widgets[p.name] = w

            def _make_param(p: ParamSpec, handle: Any):
                def _cb(event: viser.GuiEvent) -> None:
                    if cs.updating_gui:
                        return
                    value = L.checked(cs, handle)
                    if value is None:
                        return
                    cs.pipeline_params[name] = {**cs.pipeline_params.get(name, {}), p.name: value}
                    subscribe_pipelines(app, cs)

                return _cb

            w.on_update(_make_param(p, w))
        cs.handles[f"pipeline_{name}_params"] = widgets


def _ready_callback(app: AppState, cs: ClientState, name: str, folder: Any) -> Callable[[str | None], None]:
    def ready(reason: str | None) -> None:
        _build_pipeline_controls(app, cs, name, folder, reason)

    return ready


def build_pipelines_panel(client: viser.ClientHandle, app: AppState, cs: ClientState) -> None:
    gui = client.gui
    guard = L.guard_of(cs)
    pool: WorkerPool = app.workers
    for name, spec in pool.specs.items():
        with gui.add_folder(plain(spec.title), expand_by_default=True) as folder:
            run = L.Flag("Run", False, plain(spec.description) or None)
            on = guard.watch(run.add(gui, disabled=True), run)
            cs.handles[f"pipeline_{name}_on"] = on
            cs.handles[f"pipeline_{name}_status"] = gui.add_markdown("_loading…_")

            def _make_on(name: str, handle: viser.GuiCheckboxHandle):
                def _cb(event: viser.GuiEvent) -> None:
                    if cs.updating_gui:
                        return
                    set_pipeline(app, cs, name, bool(handle.value))

                return _cb

            on.on_update(_make_on(name, on))
        pool.when_ready(name, _ready_callback(app, cs, name, folder))
    rerun = guard.watch(
        gui.add_button("Re-run current frame", icon=viser.Icon.REFRESH), L.Button("Re-run current frame")
    )
    cs.handles["rerun"] = rerun

    @rerun.on_click
    def _(event: viser.GuiEvent) -> None:
        rerun_current(app, cs)

    with gui.add_folder("Latency per stage (ms)", expand_by_default=True) as folder:
        cs.handles["latency_folder"] = folder
        cs.handles["latency_text"] = gui.add_markdown("_no pipeline running_")


def update_pipeline_status(app: AppState, cs: ClientState, index: int) -> None:
    """Status line of each pipeline for the shown frame (called by the player)."""
    workers = active_workers(cs)
    for name in app.workers.specs:
        md = cs.handles.get(f"pipeline_{name}_status")
        if md is None or not app.workers.known(name) or app.workers.availability(name) is not None:
            continue
        w = workers.get(name)
        if w is None:
            text = "_off_"
        else:
            r = w.cached(index)
            if r is not None:
                lat = getattr(r, "latency_ms", None) or {}
                lat = dict(lat)
                total = (
                    float(lat["total"])
                    if "total" in lat
                    else (sum(float(v) for v in lat.values()) if lat else None)
                )
                text = f"✓ frame {index}" + (f" · {total:.0f} ms" if total is not None else "")
                reason = getattr(r, "reason", "")
                if reason:
                    text += f" · *{inert(reason, 200)}*"
            elif w.fatal is not None or index in w.failed:
                text = f"⚠ {inert(w.fatal or w.failed.get(index, ''), 200)}"
            elif w.status.startswith("error"):
                text = f"⚠ {inert(w.status, 160)}"
            else:
                text = f"… {inert(w.status)} · {w.processed} done · {w.dropped} dropped"
        if md.content != text:
            md.content = text


def latency_summary(rows: list[tuple[int, dict[str, float]]]) -> str:
    """The latency line over results ``(frame, {stage: ms})``: each stage's median, not its mean (one
    initialisation frame, a detector's first run with its model load, would dominate a mean)."""
    names = sorted({k for _, d in rows for k in d})
    medians = {n: float(np.median(v)) for n in names if (v := [d[n] for _, d in rows if n in d])}
    return f"median of the last {len(rows)} results · " + " · ".join(
        f"{inert(n)}: **{m:.1f}**" for n, m in medians.items() if np.isfinite(m)
    )


def update_latency_plot(app: AppState, cs: ClientState, *, min_interval_s: float = 0.5) -> None:
    """Refresh the per-stage latency plot (at most every ``min_interval_s``)."""
    now = time.monotonic()
    if now - cs.extras.get("latency_t", 0.0) < min_interval_s:
        return
    cs.extras["latency_t"] = now
    workers = active_workers(cs)
    rows: list[tuple[int, dict[str, float]]] = []
    for name, w in workers.items():
        for index, stages, total in list(w.latency):
            d = {f"{name}.{k}": v for k, v in stages.items() if k != "total"} if stages else {}
            d[f"{name} total"] = total
            rows.append((index, d))
    folder = cs.handles.get("latency_folder")
    text = cs.handles.get("latency_text")
    if not rows:
        if text is not None:
            text.content = "_no pipeline running_"
        return
    rows = rows[-240:]
    names = sorted({k for _, d in rows for k in d})
    x = np.arange(len(rows), dtype=np.float64)
    cols = [np.array([d.get(n, np.nan) for _, d in rows], dtype=np.float64) for n in names]
    # a stage that did not run on a frame (e.g. initialisation) took 0 ms there; NaN would break the plot
    data = [x] + [np.nan_to_num(col, nan=0.0) for col in cols]
    if text is not None:
        text.content = latency_summary(rows)
    plot = cs.handles.get("latency_plot")
    if plot is not None and cs.extras.get("latency_names") == names:
        plot.data = tuple(data)
        return
    if plot is not None:
        plot.remove()
    series: list[uplot.Series] = [uplot.Series(label="sample")]
    for i, n in enumerate(names):
        series.append(uplot.Series(label=plain(n), stroke=STAGE_COLORS[i % len(STAGE_COLORS)], width=1.5))
    if folder is None:
        return
    with folder:
        cs.handles["latency_plot"] = cs.client.gui.add_uplot(
            tuple(data),
            tuple(series),
            aspect=1.6,
            scales={"x": uplot.Scale(time=False)},
            legend=uplot.Legend(show=True),
        )
    cs.extras["latency_names"] = names
