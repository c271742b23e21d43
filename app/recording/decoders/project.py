"""The project's own JSON topics (``app.constants.SCHEMA_*``) and any other JSON topic (as a plain dict)."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from mcap.records import Schema

from app.constants import SCHEMA_KEYPOINTS
from app.recording.decoders import KIND_JSON, KIND_KEYPOINTS, TopicDecoder
from app.recording.errors import DecodeError
from pipelines.common.types import Keypoints


def _json(data: bytes) -> Any:
    try:
        value = json.loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise DecodeError(f"payload of {len(data)} bytes is not valid JSON: {e}") from None
    if not isinstance(value, dict):
        raise DecodeError(f"JSON payload is a {type(value).__name__}; expected an object")
    return value


def keypoints_from_json(d: dict[str, Any]) -> Keypoints:
    """``{"names", "x", "y", "confidence"}`` (optionally ``"xyz_m"`` and ``"xyz_frame"``) -> Keypoints."""
    try:
        names = tuple(str(n) for n in d["names"])
        xy = np.stack([np.asarray(d["x"], np.float64), np.asarray(d["y"], np.float64)], axis=1)
    except (KeyError, TypeError, ValueError) as e:
        raise DecodeError(f"{SCHEMA_KEYPOINTS} needs names, x and y of equal length ({e})") from None
    try:
        conf = np.asarray(d.get("confidence", np.ones(len(names))), np.float64)
    except (TypeError, ValueError) as e:
        raise DecodeError(f"{SCHEMA_KEYPOINTS} confidence must be a list of numbers ({e})") from None
    if xy.shape[0] != len(names) or conf.shape != (len(names),):
        raise DecodeError(
            f"{SCHEMA_KEYPOINTS} has {len(names)} names, {xy.shape[0]} points and {conf.size} confidences"
        )
    xyz = d.get("xyz_m")
    try:
        xyz_m = np.asarray(xyz, np.float64).reshape(len(names), 3) if xyz is not None else None
    except (TypeError, ValueError) as e:
        raise DecodeError(
            f"{SCHEMA_KEYPOINTS} xyz_m must be {len(names)} points of 3 numbers ({e})"
        ) from None
    return Keypoints(names=names, xy=xy, confidence=conf, xyz_m=xyz_m, xyz_frame=str(d.get("xyz_frame", "")))


def keypoints_to_json(k: Keypoints) -> dict[str, Any]:
    out: dict[str, Any] = {
        "names": list(k.names),
        "x": [float(v) for v in k.xy[:, 0]],
        "y": [float(v) for v in k.xy[:, 1]],
        "confidence": [float(v) for v in k.confidence],
    }
    if k.xyz_m is not None:
        out["xyz_m"] = np.asarray(k.xyz_m, np.float64).tolist()
        out["xyz_frame"] = k.xyz_frame
    return out


class ProjectJsonFactory:
    """Every ``json`` channel not claimed before: keypoints become Keypoints, the rest stay dicts."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> TopicDecoder | None:
        if message_encoding != "json":
            return None
        if schema is not None and schema.name == SCHEMA_KEYPOINTS:

            def decode(data: bytes) -> Any:
                return keypoints_from_json(_json(data))

            return TopicDecoder(KIND_KEYPOINTS, decode, "json")
        return TopicDecoder(KIND_JSON, _json, "json")
