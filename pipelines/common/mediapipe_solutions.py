"""mediapipe's legacy ``solutions`` (pose, hands, face detection, selfie segmentation), imported once.

Only ``mediapipe==0.10.21`` has them with their models inside the wheel (nothing is downloaded); each
backend that uses one calls :func:`solutions` with what it needs them for, and a missing or newer
mediapipe is one :class:`MissingDependencyError` line that says how to install the right one.
"""

from __future__ import annotations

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
