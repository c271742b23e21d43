"""Background pipeline workers: one thread per (recording, pipeline, parameters), results shared.

A tab asks a worker for the frame it shows; each tab has one pending slot per worker, so a newer
request replaces an older one that has not started (frames are dropped, not queued, when a
pipeline is slower than playback). Results go into the shared :class:`ResultCache`; the tabs
showing that frame are told to redraw.

Pipelines are imported lazily by name (their runners land in ``pipelines/``); a pipeline whose
runner cannot be imported shows as "not available" with the reason. A pipeline error during replay
becomes a notification and a log line (``warn_or_raise``: it raises in strict mode, which tests use,
and the error is then kept in ``PipelineWorker.errors``), never a dead server.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import logging
import math
import os
import threading
import time
import traceback
import typing
from collections import deque
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.server.cache import ResultCache
from app.server.library import RecordingKey, SharedRecording
from pipelines.common.errors import HandoverStudioError, MissingDependencyError, warn_or_raise
from pipelines.common.types import Frame

log = logging.getLogger("handover_studio.server.workers")


# --------------------------------------------------------------------------------------------------
# Pipeline descriptions (what the pipelines panel shows and how a worker builds a runner)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ParamSpec:
    """One editable parameter of a pipeline's config dataclass."""

    name: str
    kind: str  # "choice" | "float" | "int" | "bool" | "text"
    default: Any
    choices: tuple[str, ...] = ()
    help: str = ""


@dataclass(frozen=True)
class PipelineSpec:
    """How to find, configure and step one pipeline.

    ``choice_sources`` maps a config field to ``"module:attribute"`` of a
    :class:`~pipelines.common.registry.Registry` whose names become the field's dropdown.
    """

    name: str
    title: str
    runner: str  # "module:Class"
    config: str  # "module:Class"
    choice_sources: dict[str, str] = field(default_factory=dict)
    stateful: bool = True  # results depend on the previous frames (trackers, temporal filters)
    description: str = ""
    # When the pipeline of this name also runs in the tab, its result's ``box_xywh`` at the same frame is
    # this pipeline's ``step(frame, object_box=...)`` (the pose pipeline seeks the mask in the tracker's box)
    object_box_from: str = ""

    def _load(self, ref: str) -> Any:
        module_name, _, attr = ref.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as e:
            raise HandoverStudioError(
                f"{self.title}: not available ({module_name} cannot be imported: {e})"
            ) from e
        try:
            return getattr(module, attr)
        except AttributeError:
            raise HandoverStudioError(f"{self.title}: not available ({module_name} has no {attr})") from None

    def availability(self) -> str | None:
        """``None`` when the runner imports, else the reason it does not."""
        try:
            self._load(self.runner)
            self._load(self.config)
        except HandoverStudioError as e:
            return str(e)
        except Exception as e:  # a half-written module can fail with anything
            return f"{self.title}: not available ({type(e).__name__}: {e})"
        return None

    def params(self) -> list[ParamSpec]:
        """The config dataclass's fields as GUI parameters (registries give dropdown choices)."""
        cfg_cls = self._load(self.config)
        try:
            hints = typing.get_type_hints(cfg_cls)
        except Exception:
            hints = {}
        out: list[ParamSpec] = []
        for f in dataclasses.fields(cfg_cls):
            if f.name.startswith("_"):
                continue
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                continue
            typ = hints.get(f.name, type(default))
            help_text = str(f.metadata.get("help", "")) if f.metadata else ""
            choices: tuple[str, ...] = ()
            if f.name in self.choice_sources:
                try:
                    reg = self._load(self.choice_sources[f.name])
                    choices = tuple(reg.names()) if hasattr(reg, "names") else tuple(reg)
                except Exception:
                    choices = ()
            if choices:
                if str(default) not in choices:
                    choices = (str(default), *choices)
                out.append(ParamSpec(f.name, "choice", str(default), choices, help_text))
            elif typ is bool or isinstance(default, bool):
                out.append(ParamSpec(f.name, "bool", bool(default), help=help_text))
            elif typ is int or (isinstance(default, int) and not isinstance(default, bool)):
                out.append(ParamSpec(f.name, "int", int(default), help=help_text))
            elif typ is float or isinstance(default, float):
                if math.isfinite(float(default)):  # an infinite default (a bound that is off) stays as it is
                    out.append(ParamSpec(f.name, "float", float(default), help=help_text))
            elif isinstance(default, str):
                out.append(ParamSpec(f.name, "text", default, help=help_text))
            # tuples, nested configs etc. stay at their defaults (not editable from the GUI)
        return out

    def create(self, params: dict[str, Any], models_dir: Path | None) -> Any:
        runner_cls = self._load(self.runner)
        cfg_cls = self._load(self.config)
        valid = {f.name for f in dataclasses.fields(cfg_cls)}
        cfg = cfg_cls(**{k: v for k, v in params.items() if k in valid})
        kwargs: dict[str, Any] = {}
        import inspect

        sig = inspect.signature(runner_cls)
        if "models_dir" in sig.parameters:
            kwargs["models_dir"] = models_dir
        return runner_cls(cfg, **kwargs)


PIPELINES: dict[str, PipelineSpec] = {
    "pose": PipelineSpec(
        name="pose",
        title="Occlusion-aware pose",
        runner="pipelines.occlusion_pose.runner:PosePipeline",
        config="pipelines.occlusion_pose.runner:PoseConfig",
        choice_sources={
            "keypoints": "pipelines.common.keypoints:KEYPOINT_BACKENDS",
            "segmenter": "pipelines.common.segmenters:SEGMENTERS",
            "chest_side": "pipelines.occlusion_pose.runner:CHEST_SIDES",
        },
        stateful=False,  # each frame on its own: a +10 step must not run the 9 frames in between first
        description="Keypoints, arm correction, upper-body polygon, object mask, 14-joint robot pose.",
        object_box_from="tracker",  # both on: the two pipelines share the object
    ),
    "tracker": PipelineSpec(
        name="tracker",
        title="Fast object tracker",
        runner="pipelines.fast_tracking.runner:FastTracker",
        config="pipelines.fast_tracking.config:TrackerConfig",
        choice_sources={
            "matcher": "pipelines.fast_tracking.siamese:MATCHERS",
            "flow_motion": "pipelines.fast_tracking.flow:MOTIONS",
            "flow_measure": "pipelines.fast_tracking.config:FLOW_MEASURES",
            "depth_size_distance": "pipelines.fast_tracking.config:SIZE_DISTANCES",
            "depth_segment": "pipelines.fast_tracking.config:DEPTH_SEGMENTS",
            "ablation": "pipelines.fast_tracking.config:ABLATIONS",
            "siamese_mode": "pipelines.fast_tracking.siamese:WORKER_MODES",
            "detector": "pipelines.common.detectors:DETECTORS",
            "keypoints": "pipelines.common.keypoints:KEYPOINT_BACKENDS",
        },
        stateful=True,
        description="Detector, skeleton, optical flow, depth and Siamese boxes fused by a Kalman filter.",
    ),
}


def gt_box_of(frame: Frame) -> tuple[float, float, float, float] | None:
    """The frame's ground-truth box ``(x, y, w, h)`` if the recording has one and the object is visible."""
    gt = frame.extras.get("gt_box") if frame.extras else None
    if not isinstance(gt, dict) or gt.get("absent"):
        return None
    box = gt.get("box_xywh")
    if box is None or len(box) != 4:
        return None
    x, y, w, h = (float(v) for v in box)
    if w <= 0 or h <= 0:
        return None
    return (x, y, w, h)


ObjectBox = tuple[float, float, float, float] | None


def step_runner(
    spec: PipelineSpec, runner: Any, frame: Frame, *, continues: bool, object_box: ObjectBox = None
) -> Any:
    """One pipeline step. A tracker is re-initialised (from the ground-truth box when the recording
    has one, as GOT-10k gives the first frame's box; else by its own detector) whenever the frame does
    not continue the previous one (a seek backwards or more than :data:`MAX_GAP_FRAMES` ahead).
    ``object_box`` goes to a pipeline that takes one (:attr:`PipelineSpec.object_box_from`)."""
    if spec.name == "tracker" and not continues and hasattr(runner, "reset"):
        runner.reset(gt_box_of(frame))
    elif not continues and hasattr(runner, "reset") and spec.name != "tracker":
        with contextlib.suppress(TypeError):
            runner.reset()
    if spec.object_box_from:
        return runner.step(frame, object_box=object_box)
    return runner.step(frame)


def box_of(result: Any) -> ObjectBox:
    """A result's ``box_xywh`` as plain floats (a cache key), ``None`` when it has none."""
    box = getattr(result, "box_xywh", None)
    if box is None:
        return None
    x, y, w, h = (float(v) for v in box)
    return (x, y, w, h)


# --------------------------------------------------------------------------------------------------
# Workers
# --------------------------------------------------------------------------------------------------


MAX_GAP_FRAMES = 15  # a forward jump up to this many frames continues a stateful pipeline; more resets it


def params_key(params: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted((k, v if isinstance(v, Hashable) else repr(v)) for k, v in params.items()))


@dataclass(frozen=True)
class WorkerKey:
    """One worker: its recording, pipeline and parameters, and the worker whose box it takes (if any)."""

    recording: RecordingKey
    pipeline: str
    params: tuple[tuple[str, Any], ...]
    box_source: WorkerKey | None = None

    def result_key(self, index: int, object_box: ObjectBox = None) -> tuple[Any, ...]:
        """The result cache's key of frame ``index``, with the object box the pipeline was given (None:
        none). A pose result depends on the box, so one computed without the tracker (or with another
        box) never stands for the one with it; with the same box (or none) two workers share it."""
        return (self.recording, self.pipeline, self.params, int(index), object_box)


ResultListener = Callable[["PipelineWorker", int, Any], None]


class PipelineWorker:
    """A thread that steps one pipeline over the frames its tabs ask for.

    With ``box_source`` (the tracker's worker, for the pose pipeline: ``PipelineSpec.object_box_from``),
    a frame is stepped once the source has its result there, with the source's box as the object box;
    the result is cached under that box (:meth:`WorkerKey.result_key`).
    """

    def __init__(
        self,
        key: WorkerKey,
        spec: PipelineSpec,
        params: dict[str, Any],
        recording: SharedRecording,
        cache: ResultCache,
        *,
        models_dir: Path | None = None,
        on_result: ResultListener | None = None,
        on_error: Callable[[PipelineWorker, BaseException], None] | None = None,
        box_source: PipelineWorker | None = None,
    ) -> None:
        self.key = key
        self.box_source = box_source
        self.dependents: set[PipelineWorker] = set()  # workers waiting for this one's boxes
        if box_source is not None:
            box_source.dependents.add(self)
        self.spec = spec
        self.params = dict(params)
        self.recording = recording
        self.cache = cache
        self.models_dir = models_dir
        self.on_result = on_result
        self.on_error = on_error
        self._pending: dict[int, int] = {}  # client id -> frame index (latest request wins)
        self._skip_catch_up: set[int] = set()  # frames asked without stepping the ones in between
        self._order: deque[int] = deque()
        self._cond = threading.Condition()
        self._stop = False
        self._runner: Any = None
        self._last_index: int | None = None
        self.status = "idle"
        self.errors: list[str] = []
        self.processed = 0
        self.dropped = 0
        self.latency: deque[tuple[int, dict[str, float], float]] = deque(maxlen=300)
        self.subscribers: set[int] = set()
        self.failed: dict[int, str] = {}  # frame -> error; not retried until a re-run
        self.fatal: str | None = None  # e.g. missing weights: nothing is retried until a re-run
        self._last_notice_s = -1e9
        self.suppressed_notices = 0
        self._thread = threading.Thread(target=self._run, name=f"pipeline-{spec.name}", daemon=True)
        self._thread.start()

    # ---- requests ----------------------------------------------------------------------------
    def object_box(self, index: int) -> tuple[bool, ObjectBox]:
        """Whether the object box of frame ``index`` is known yet, and the box: the box source's result
        there (None when it has no box, or failed on that frame); no source: known, None."""
        src = self.box_source
        if src is None:
            return True, None
        r = src.cached(index)
        if r is not None:
            return True, box_of(r)
        return src.done(index), None

    def _result_key(self, index: int) -> tuple[Any, ...] | None:
        """The cache key of ``index``'s result, None while its object box is not known."""
        known, box = self.object_box(index)
        return self.key.result_key(index, box) if known else None

    def cached(self, index: int) -> Any | None:
        rkey = self._result_key(index)
        return None if rkey is None else self.cache.get(rkey)

    def done(self, index: int) -> bool:
        """A result, or a failure that will not be retried, exists for ``index``."""
        if self.fatal is not None or index in self.failed:
            return True
        rkey = self._result_key(index)
        return rkey is not None and rkey in self.cache

    def request(self, client_id: int, index: int, *, catch_up: bool = True) -> None:
        """Ask for frame ``index`` for a tab; replaces that tab's previous, not yet started request.
        ``catch_up=False``: a stateful pipeline skips the frames in between, as while playing (a tracker
        asked ahead of the frame the others still work on)."""
        if self.done(index):
            return
        with self._cond:
            prev = self._pending.get(client_id)
            if prev is not None and prev != index:
                self.dropped += 1
            if catch_up:
                self._skip_catch_up.discard(int(index))
            else:
                self._skip_catch_up.add(int(index))
            self._pending[client_id] = int(index)
            if client_id not in self._order:
                self._order.append(client_id)
            self._cond.notify()

    def rerun(self, client_id: int, index: int) -> None:
        """Forget the cached result of ``index`` and compute it again."""
        rkey = self._result_key(index)
        if rkey is not None:
            self.cache.discard(rkey)
        self.failed.pop(index, None)
        if self.fatal is not None:
            self.fatal = None
            self.status = "idle"
        self.request(client_id, index)

    def busy(self) -> bool:
        with self._cond:
            return bool(self._pending) or self.status == "running"

    def stop(self) -> None:
        if self.box_source is not None:
            self.box_source.dependents.discard(self)
        with self._cond:
            self._stop = True
            self._cond.notify_all()

    def wake(self) -> None:
        """A box this worker may be waiting for has arrived."""
        with self._cond:
            self._cond.notify_all()

    def _wake_dependents(self) -> None:
        for d in list(self.dependents):
            d.wake()

    def join(self, timeout: float | None = None) -> None:
        self._thread.join(timeout)

    # ---- the thread ----------------------------------------------------------------------------
    def _next(self) -> tuple[int, int] | None:
        with self._cond:
            while not self._stop and not self._pending:
                self._cond.wait(0.5)
            if self._stop:
                return None
            while self._order:
                cid = self._order.popleft()
                if cid in self._pending:
                    return cid, self._pending.pop(cid)
            cid, idx = next(iter(self._pending.items()))
            del self._pending[cid]
            return cid, idx

    def _await_box(self, client_id: int, index: int) -> bool:
        """Wait until the box source is done with ``index``. False when this worker stops, the tab asked
        for another frame meanwhile (this request is dropped), or another tab's request waits (this one
        goes back in line behind it)."""
        src = self.box_source
        if src is None:
            return True
        with self._cond:  # done() is checked under the lock the source's wake-up takes: none is lost
            while not src.done(index):
                self.status = f"waiting for the {src.spec.name}'s box"
                if self._stop:
                    return False
                if client_id in self._pending:
                    self.dropped += 1
                    return False
                if self._pending:
                    self._pending[client_id] = index
                    self._order.append(client_id)
                    self._cond.wait(0.02)
                    return False
                self._cond.wait(0.05)
        return True

    def _catch_up(self, index: int) -> None:
        """Step the frames between the last one and ``index`` (caching their results) until a newer
        request arrives; an error there ends the catch-up and the frame itself is tried as usual."""
        assert self._last_index is not None and self.box_source is None  # only the tracker catches up
        for j in range(self._last_index + 1, index):
            with self._cond:
                if self._pending or self._stop:
                    return
            rkey = self.key.result_key(j)
            try:
                result = step_runner(self.spec, self._runner, self.recording.frame(j), continues=True)
            except Exception:
                log.debug("catching up on frame %d failed", j, exc_info=True)
                return
            self._last_index = j
            self.cache.put(rkey, result)
            self.processed += 1
            self._wake_dependents()

    def _run(self) -> None:
        while True:
            item = self._next()
            if item is None:
                break
            client_id, index = item
            if self.key.result_key(index) in self.cache and self.box_source is None:
                continue
            self.status = "running"
            try:
                if self._runner is None:  # loads while the box source works on the frame's box
                    self.status = "loading"
                    self._runner = self.spec.create(self.params, self.models_dir)
                    self.status = "running"
                if not self._await_box(client_id, index):
                    self.status = "idle"
                    continue
                _, object_box = self.object_box(index)
                rkey = self.key.result_key(index, object_box)
                if rkey in self.cache:
                    self.status = "idle"
                    continue
                self.status = "running"
                frame = self.recording.frame(index)
                # Frames skipped while the pipeline is slower than playback are what a robot would skip
                # too: keep the tracker's state across small forward gaps; reset on a seek. When nothing
                # newer waits (paused, stepping +10), the skipped frames are stepped first, so the result
                # is the one a sequential run (`track`) gives.
                continues = self._last_index is not None and 0 < index - self._last_index <= MAX_GAP_FRAMES
                with self._cond:
                    skip = index in self._skip_catch_up
                    self._skip_catch_up.discard(index)
                if continues and self.spec.stateful and self.box_source is None and not skip:
                    self._catch_up(index)
                t0 = time.perf_counter()
                result = step_runner(
                    self.spec, self._runner, frame, continues=continues, object_box=object_box
                )
                total_ms = (time.perf_counter() - t0) * 1e3
                self._last_index = index
                self.cache.put(rkey, result)
                self.processed += 1
                self._wake_dependents()
                stages = getattr(result, "latency_ms", None) or {}
                self.latency.append((index, {k: float(v) for k, v in dict(stages).items()}, total_ms))
                self.status = "idle"
                if self.on_result is not None:
                    self.on_result(self, index, result)
            except Exception as e:  # any pipeline failure: report, keep serving
                self._last_index = None
                self.status = f"error: {e}"
                detail = f"{self.spec.title} failed on frame {index} of {self.recording.name}: {type(e).__name__}: {e}"
                self.errors.append(detail)
                del self.errors[:-100]
                self.failed[index] = str(e)
                if len(self.failed) > 10_000:
                    self.failed.pop(next(iter(self.failed)))
                self._wake_dependents()
                log.debug("%s\n%s", detail, traceback.format_exc())
                if isinstance(e, MissingDependencyError) or (
                    isinstance(e, HandoverStudioError) and "not available" in str(e)
                ):
                    # Missing weights or packages fail every frame the same way: stop until a re-run.
                    self._runner = None
                    self.fatal = str(e)
                    self.status = f"error: {e}"
                try:
                    warn_or_raise(HandoverStudioError(detail))
                except HandoverStudioError as strict_error:
                    log.error("%s", strict_error)
                now = time.monotonic()
                if now - self._last_notice_s < 10.0:  # a pipeline failing every frame: one notice per 10 s
                    self.suppressed_notices += 1
                    continue
                self._last_notice_s = now
                if self.on_error is not None:
                    try:
                        self.on_error(self, e)
                    except Exception:
                        log.exception("error callback failed")
        runner, self._runner = self._runner, None
        if runner is not None and hasattr(runner, "close"):
            try:
                runner.close()
            except Exception:
                log.debug("closing %s failed", self.spec.name, exc_info=True)


class WorkerPool:
    """Workers by key; a worker lives while some tab subscribes to it."""

    def __init__(
        self,
        cache: ResultCache,
        *,
        models_dir: Path | None = None,
        specs: dict[str, PipelineSpec] | None = None,
        on_result: ResultListener | None = None,
        on_error: Callable[[PipelineWorker, BaseException], None] | None = None,
    ) -> None:
        self.cache = cache
        env_models = os.environ.get("HANDOVER_STUDIO_MODELS")
        self.models_dir = models_dir or (Path(env_models) if env_models else None)
        self.specs = dict(PIPELINES if specs is None else specs)
        self.on_result = on_result
        self.on_error = on_error
        self._workers: dict[WorkerKey, PipelineWorker] = {}
        self._lock = threading.Lock()
        self._availability: dict[str, str | None] = {}
        self._params: dict[str, list[ParamSpec]] = {}
        self._waiting: dict[str, list[Callable[[str | None], None]]] = {}
        self._warm_thread: threading.Thread | None = None

    def warm_up(self) -> None:
        """Import every pipeline's runner in the background (torch and models take seconds to import),
        so a tab's GUI never waits for it; :meth:`when_ready` callbacks run as each one is known."""
        if self._warm_thread is not None:
            return

        def run() -> None:
            for name in list(self.specs):
                self._check(name)

        self._warm_thread = threading.Thread(target=run, name="pipeline-imports", daemon=True)
        self._warm_thread.start()

    def _check(self, name: str) -> str | None:
        reason = self.specs[name].availability()
        params: list[ParamSpec] = []
        if reason is None:
            try:
                params = self.specs[name].params()
            except Exception as e:
                log.warning("%s: parameters unavailable: %s", name, e)
        with self._lock:
            self._availability[name] = reason
            self._params[name] = params
            waiting = self._waiting.pop(name, [])
        for cb in waiting:
            try:
                cb(reason)
            except Exception:
                log.exception("pipeline-ready callback failed")
        return reason

    def known(self, name: str) -> bool:
        with self._lock:
            return name in self._availability

    def availability(self, name: str, *, refresh: bool = False) -> str | None:
        """``None`` when the pipeline can run, else why not (imports it now if not yet known)."""
        with self._lock:
            if name in self._availability and not refresh:
                return self._availability[name]
        return self._check(name)

    def params(self, name: str) -> list[ParamSpec]:
        self.availability(name)
        with self._lock:
            return list(self._params.get(name, []))

    def when_ready(self, name: str, callback: Callable[[str | None], None]) -> None:
        """Call ``callback(reason)`` once the pipeline's availability is known (at once if it is)."""
        with self._lock:
            if name not in self._availability:
                self._waiting.setdefault(name, []).append(callback)
                return
            reason = self._availability[name]
        callback(reason)

    def subscribe(
        self,
        client_id: int,
        recording: SharedRecording,
        pipeline: str,
        params: dict[str, Any],
        box_source: PipelineWorker | None = None,
    ) -> PipelineWorker:
        """The worker of ``pipeline`` with ``params`` on ``recording`` (taking its object box from
        ``box_source``'s results when given), shared with the tabs that ask for the same."""
        key = WorkerKey(
            recording.key, pipeline, params_key(params), None if box_source is None else box_source.key
        )
        with self._lock:
            w = self._workers.get(key)
            if w is None:
                w = PipelineWorker(
                    key,
                    self.specs[pipeline],
                    params,
                    recording,
                    self.cache,
                    models_dir=self.models_dir,
                    on_result=self.on_result,
                    on_error=self.on_error,
                    box_source=box_source,
                )
                self._workers[key] = w
            w.subscribers.add(client_id)
            return w

    def unsubscribe(self, client_id: int, worker: PipelineWorker | None) -> None:
        if worker is None:
            return
        with self._lock:
            worker.subscribers.discard(client_id)
            if not worker.subscribers and self._workers.get(worker.key) is worker:
                del self._workers[worker.key]
                worker.stop()

    def workers(self) -> list[PipelineWorker]:
        with self._lock:
            return list(self._workers.values())

    def stop_all(self) -> None:
        with self._lock:
            items = list(self._workers.values())
            self._workers.clear()
        for w in items:
            w.stop()
        for w in items:
            w.join(2.0)
