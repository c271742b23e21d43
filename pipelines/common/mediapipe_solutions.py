"""mediapipe's legacy ``solutions`` (pose, hands, face detection, selfie segmentation), imported once.

Only ``mediapipe==0.10.21`` has them with their models inside the wheel (nothing is downloaded); each
backend that uses one calls :func:`solutions` with what it needs them for, and a missing or newer
mediapipe is one :class:`MissingDependencyError` line that says how to install the right one.

Each graph logs start-up lines from C++ straight to the process's standard error (TFLite's XNNPACK
delegate, "Feedback manager requires a model with a single signature inference", "Using NORM_RECT
without IMAGE_DIMENSIONS"): two to four per graph, in every worker of a benchmark. Neither
``GLOG_minloglevel`` nor ``TF_CPP_MIN_LOG_LEVEL`` reaches them. :func:`quiet_graph` builds a graph with
those lines held back, and holds them on its calls until one finds something (its models are then
open); every other line written meanwhile is passed on unchanged.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import Any

from pipelines.common.errors import MissingDependencyError

INSTALL = '.venv/bin/pip install --no-deps mediapipe==0.10.21 absl-py attrs flatbuffers "protobuf<5"'


def solutions(what: str) -> Any:
    """``mediapipe.solutions``; ``what`` names the feature in the error (e.g. "mediapipe hands")."""
    try:
        import mediapipe as mp  # type: ignore[import-untyped]

        return mp.solutions
    except (ImportError, AttributeError) as e:
        raise MissingDependencyError(
            f"{what} need mediapipe==0.10.21 (the last with the legacy solutions and their bundled "
            f"models): {INSTALL}"
        ) from e


STARTUP_NOISE: tuple[bytes, ...] = (
    b"Created TensorFlow Lite XNNPACK delegate for CPU",
    b"All log messages before absl::InitializeLog() is called are written to STDERR",
    b"inference_feedback_manager.cc",
    b"landmark_projection_calculator.cc",
)
"""Substrings of the start-up lines :func:`drop_startup_lines` drops."""
_STDERR_LOCK = threading.Lock()


def drop_startup_lines(data: bytes) -> bytes:
    """``data`` without its lines that contain one of :data:`STARTUP_NOISE`."""
    lines = data.splitlines(keepends=True)
    return b"".join(line for line in lines if not any(n in line for n in STARTUP_NOISE))


@contextmanager
def held_startup_lines() -> Iterator[None]:
    """Standard error (file descriptor 2, which the C++ logs write to) goes to a temporary file for the
    block; after it, what was written there is written back without the start-up lines. One block at
    a time (a lock): a second thread's block waits rather than saving the first's redirection as its
    original. Where descriptor 2 cannot be duplicated the block runs unchanged."""
    with _STDERR_LOCK:
        try:
            saved = os.dup(2)
        except OSError:
            yield
            return
        try:
            with tempfile.TemporaryFile() as held:
                _flush_stderr()
                os.dup2(held.fileno(), 2)
                try:
                    yield
                finally:
                    _flush_stderr()
                    os.dup2(saved, 2)
                    held.seek(0)
                    rest = memoryview(drop_startup_lines(held.read()))
                    while rest:
                        rest = rest[os.write(2, rest) :]
        finally:
            os.close(saved)


def _flush_stderr() -> None:
    if sys.stderr is not None:
        with suppress(OSError, ValueError):  # closed, or a broken pipe: nothing of ours to keep in order
            sys.stderr.flush()


MAX_HELD_CALLS = 50
"""A graph that has found nothing after this many calls is taken as opened (its later models' lines,
if any, are then written as they come)."""


class _QuietGraph:
    """A mediapipe graph whose calls run in :func:`held_startup_lines` until one of them finds something.

    A graph opens its models when it starts (on its own threads: :func:`quiet_graph` waits for them) and
    lazily: the hand landmark model (and with it "NORM_RECT") runs the first time the palm detector
    finds a palm, not on the first call."""

    def __init__(self, graph: Any) -> None:
        self._graph = graph
        self._held_calls = 0

    def process(self, *args: Any, **kwargs: Any) -> Any:
        if self._held_calls >= MAX_HELD_CALLS:
            return self._graph.process(*args, **kwargs)
        with held_startup_lines():
            out = self._graph.process(*args, **kwargs)
        # solutions' outputs are namedtuples whose fields are None where nothing was found
        fields = getattr(out, "_fields", None)
        found = any(getattr(out, f) is not None for f in fields) if fields else out is not None
        self._held_calls = MAX_HELD_CALLS if found else self._held_calls + 1
        return out

    def close(self) -> None:
        self._graph.close()


def quiet_graph(build: Callable[[], Any]) -> Any:
    """The graph ``build()`` makes (a ``solutions`` object or a ``SolutionBase``), built and called with
    its start-up lines held back."""
    with held_startup_lines():
        graph = build()
        # the calculators open on the graph's own threads after it is built, logging as they do (the
        # lines came seconds later, at whatever the caller did next): wait for them here
        wait = getattr(getattr(graph, "_graph", None), "wait_until_idle", None)
        if callable(wait):
            wait()
    return _QuietGraph(graph)
