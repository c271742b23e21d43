"""Write recordings: ROS 2 CDR schemas (so Foxglove and ROS tools open them), JSON topics, metadata.

``profile="ros2"`` (the default) writes ``sensor_msgs`` / ``tf2_msgs`` messages with full message
definitions from the rosbags type store. ``profile="foxglove-protobuf"`` and ``"foxglove-json"`` write images,
calibrations and transforms with the Foxglove schemas instead (joint states stay ROS 2, as Foxglove has no
equivalent here); the reader decodes all three the same way.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any

import cv2
import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic

from app.recording.camera_msgs import camera_to_foxglove_fields, camera_to_ros_fields
from app.recording.decoders import foxglove
from app.recording.decoders.images import RAW_ENCODINGS, encode_compressed_depth
from app.recording.decoders.project import keypoints_to_json
from app.recording.errors import RecordingError
from pipelines.common.types import CameraModel, JointState, Keypoints, Transform

PROFILES = ("ros2", "foxglove-protobuf", "foxglove-json")
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


@cache
def ros2_msgdef(type_name: str) -> str:
    """The full ROS 2 message definition (with dependencies) of e.g. ``sensor_msgs/msg/Image``."""
    from rosbags.typesys import Stores, get_typestore

    text, _ = get_typestore(Stores.ROS2_HUMBLE).generate_msgdef(type_name, ros_version=2)
    return str(text)


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nanosec": int(t_ns % 1_000_000_000)}


def _header(t_ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": _stamp(t_ns), "frame_id": frame_id}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, bytes):
        return base64.b64encode(o).decode()
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def encode_image(image: np.ndarray, format: str = "jpeg", quality: int = 90) -> bytes:
    """``HxWx3 uint8`` RGB (or ``HxW`` mono) -> JPEG / PNG bytes."""
    if image.dtype != np.uint8 and not (format == "png" and image.dtype == np.uint16):
        raise ValueError(f"cannot encode a {image.dtype} image as {format}")
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 and image.shape[2] == 3 else image
    if format in ("jpeg", "jpg"):
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    elif format == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        raise ValueError(f"unsupported image format {format!r} (jpeg, png)")
    if not ok:
        raise ValueError(f"{format} encoding failed")
    return buf.tobytes()


class RecordingWriter:
    """Context manager writing one MCAP file (zstd chunks of ``chunk_size`` bytes, with message indexes)."""

    def __init__(
        self,
        path: str | Path,
        *,
        chunk_size: int = 1 << 20,
        profile: str = "ros2",
        compression: str = "zstd",
    ) -> None:
        if profile not in PROFILES:
            raise ValueError(f"unknown profile {profile!r}; valid: {', '.join(PROFILES)}")
        if compression not in _COMPRESSION:
            raise ValueError(f"unknown compression {compression!r}; valid: {', '.join(_COMPRESSION)}")
        self.path = Path(path)
        self.profile = profile
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as e:
            raise RecordingError(self.path, f"cannot write: {e.strerror or e}") from None
        self._writer = McapWriter(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression])
        self._writer.start(profile="ros2" if profile == "ros2" else "", library="handover-studio")
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, tuple[int, int]] = {}  # topic -> (channel id, schema id)
        self._encoders: dict[str, Any] = {}
        self._sequence: dict[str, int] = {}
        self._closed = False

    # --- context manager --------------------------------------------------------------------------
    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Write the summary and index, and close the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.finish()
        finally:
            self._file.close()

    # --- low level --------------------------------------------------------------------------------
    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding)
        sid = self._schemas.get(key)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding=encoding, data=data)
            self._schemas[key] = sid
        return sid

    def _channel(self, topic: str, schema_id: int, message_encoding: str) -> int:
        entry = self._channels.get(topic)
        if entry is None:
            cid = self._writer.register_channel(
                topic=topic, message_encoding=message_encoding, schema_id=schema_id
            )
            self._channels[topic] = (cid, schema_id)
            return cid
        if entry[1] != schema_id:
            raise RecordingError(self.path, "topic already written with another schema", topic=topic)
        return entry[0]

    def write_raw(
        self,
        topic: str,
        t_ns: int,
        data: bytes,
        *,
        schema_name: str,
        schema_encoding: str,
        schema_data: bytes,
        message_encoding: str,
        publish_time_ns: int | None = None,
    ) -> None:
        """Write one already-encoded message (used by ``convert``)."""
        if self._closed:
            raise RecordingError(self.path, "writer is closed", topic=topic)
        sid = self._schema_id(schema_name, schema_encoding, schema_data)
        cid = self._channel(topic, sid, message_encoding)
        seq = self._sequence.get(topic, 0)
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=cid,
            log_time=int(t_ns),
            publish_time=int(t_ns if publish_time_ns is None else publish_time_ns),
            sequence=seq,
            data=data,
        )

    def write_ros2(self, topic: str, t_ns: int, type_name: str, message: dict[str, Any]) -> None:
        """Write a ROS 2 message given as a dict of fields, e.g. ``type_name="sensor_msgs/msg/Image"``."""
        msgdef = ros2_msgdef(type_name)
        enc = self._encoders.get(type_name)
        if enc is None:
            enc = serialize_dynamic(type_name, msgdef)[type_name]  # type: ignore[no-untyped-call]
            self._encoders[type_name] = enc
        self.write_raw(
            topic,
            t_ns,
            enc(message),
            schema_name=type_name,
            schema_encoding="ros2msg",
            schema_data=msgdef.encode(),
            message_encoding="cdr",
        )

    def _write_foxglove(self, topic: str, t_ns: int, type_name: str, fields: dict[str, Any]) -> None:
        ts = {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}
        if self.profile == "foxglove-protobuf":
            cls = foxglove.message_class(type_name)
            pb_fields = (
                {"timestamp": {"seconds": ts["sec"], "nanos": ts["nsec"]}}
                if type_name != "foxglove.FrameTransforms"
                else {}
            )
            if type_name == "foxglove.FrameTransforms":
                fields = {
                    "transforms": [
                        {**t, "timestamp": {"seconds": ts["sec"], "nanos": ts["nsec"]}}
                        for t in fields["transforms"]
                    ]
                }
            data = cls(**pb_fields, **fields).SerializeToString()
            self.write_raw(
                topic,
                t_ns,
                data,
                schema_name=type_name,
                schema_encoding="protobuf",
                schema_data=foxglove.file_descriptor_set(type_name),
                message_encoding="protobuf",
            )
            return
        body = dict(fields)
        if type_name == "foxglove.FrameTransforms":
            body = {"transforms": [{**t, "timestamp": ts} for t in fields["transforms"]]}
        else:
            body["timestamp"] = ts
        if isinstance(body.get("data"), bytes):
            body["data"] = base64.b64encode(body["data"]).decode()
        self.write_raw(
            topic,
            t_ns,
            json.dumps(body, default=_json_default).encode(),
            schema_name=type_name,
            schema_encoding="jsonschema",
            schema_data=foxglove.json_schema(type_name),
            message_encoding="json",
        )

    # --- typed helpers (the interface other slices use) ---------------------------------------------
    def write_compressed_image(
        self,
        topic: str,
        t_ns: int,
        data: bytes | np.ndarray,
        *,
        frame_id: str = "",
        format: str = "jpeg",
        quality: int = 90,
    ) -> None:
        """A compressed image: ``data`` is already-encoded bytes in ``format``, or an RGB ``uint8`` array to encode."""
        payload = encode_image(data, format, quality) if isinstance(data, np.ndarray) else bytes(data)
        if self.profile == "ros2":
            self.write_ros2(
                topic,
                t_ns,
                "sensor_msgs/msg/CompressedImage",
                {"header": _header(t_ns, frame_id), "format": format, "data": payload},
            )
        else:
            self._write_foxglove(
                topic,
                t_ns,
                "foxglove.CompressedImage",
                {"frame_id": frame_id, "format": format, "data": payload},
            )

    def write_image(
        self, topic: str, t_ns: int, image: np.ndarray, *, encoding: str, frame_id: str = ""
    ) -> None:
        """A raw image. ``image`` follows the project's conventions (colour is RGB ``HxWx3 uint8``, mono ``HxW``,
        ``16UC1`` ``uint16``, ``32FC1`` ``float32``); ``encoding`` says how it is stored (``bgr8`` swaps channels)."""
        spec = RAW_ENCODINGS.get(encoding.lower())
        if spec is None:
            raise ValueError(f"unsupported encoding {encoding!r}; valid: {', '.join(sorted(RAW_ENCODINGS))}")
        channels, dtype, order = spec
        img = np.asarray(image)
        if img.ndim == 2:
            img = img[:, :, None]
        want_in = 3 if channels == 4 else channels
        if img.ndim != 3 or img.shape[2] != want_in or img.dtype != np.dtype(dtype):
            raise ValueError(
                f"encoding {encoding} needs an {'HxWx3' if want_in == 3 else 'HxW'} {np.dtype(dtype)} image, "
                f"got {img.dtype} {image.shape}"
            )
        if order == "bgr":
            img = img[:, :, ::-1]
        elif order in ("rgba", "bgra"):
            alpha = np.full(img.shape[:2] + (1,), 255, np.uint8)
            img = np.concatenate([img[:, :, ::-1] if order == "bgra" else img, alpha], axis=2)
        img = np.ascontiguousarray(img.astype(np.dtype(dtype).newbyteorder("<"), copy=False))
        h, w = img.shape[:2]
        step = w * img.shape[2] * img.dtype.itemsize
        fields = {"height": h, "width": w, "encoding": encoding, "step": step, "data": img.tobytes()}
        if self.profile == "ros2":
            msg = {"header": _header(t_ns, frame_id), "is_bigendian": 0, **fields}
            self.write_ros2(topic, t_ns, "sensor_msgs/msg/Image", msg)
        else:
            self._write_foxglove(topic, t_ns, "foxglove.RawImage", {"frame_id": frame_id, **fields})

    def write_depth_mm(
        self, topic: str, t_ns: int, depth_m: np.ndarray, *, frame_id: str = "", compressed: bool = False
    ) -> None:
        """Depth in metres (``HxW float``, 0/NaN = none) stored as ``16UC1`` millimetres (optionally as ROS
        ``compressedDepth`` PNG)."""
        d = np.nan_to_num(np.asarray(depth_m, np.float64), nan=0.0, posinf=0.0, neginf=0.0)
        mm = np.clip(np.rint(d * 1000.0), 0, 65535).astype(np.uint16)
        if not compressed:
            self.write_image(topic, t_ns, mm, encoding="16UC1", frame_id=frame_id)
            return
        payload = encode_compressed_depth(mm)
        self.write_compressed_image(
            topic, t_ns, payload, frame_id=frame_id, format="16UC1; compressedDepth png"
        )

    def write_camera_info(self, topic: str, t_ns: int, camera: CameraModel) -> None:
        """A ``CameraInfo`` (or Foxglove ``CameraCalibration``); a calibration holding NaN or infinity,
        or a non-positive size, is refused: no reader could use it."""
        K, D = np.asarray(camera.K, np.float64), np.asarray(camera.D, np.float64)
        if not (np.all(np.isfinite(K)) and np.all(np.isfinite(D))):
            raise RecordingError(
                self.path, f"camera calibration at t={t_ns} ns holds NaN or infinity in K or D", topic=topic
            )
        if int(camera.width) <= 0 or int(camera.height) <= 0:
            raise RecordingError(
                self.path,
                f"camera calibration at t={t_ns} ns has size {camera.width}x{camera.height}",
                topic=topic,
            )
        if self.profile == "ros2":
            msg = {**camera_to_ros_fields(camera), "header": _header(t_ns, camera.frame_id)}
            self.write_ros2(topic, t_ns, "sensor_msgs/msg/CameraInfo", msg)
        else:
            self._write_foxglove(topic, t_ns, "foxglove.CameraCalibration", camera_to_foxglove_fields(camera))

    def write_joint_state(self, topic: str, t_ns: int, joints: JointState) -> None:
        msg = {
            "header": _header(t_ns, ""),
            "name": list(joints.names),
            "position": [float(x) for x in np.asarray(joints.position, np.float64)],
            "velocity": [] if joints.velocity is None else [float(x) for x in np.asarray(joints.velocity)],
            "effort": [],
        }
        self.write_ros2(topic, t_ns, "sensor_msgs/msg/JointState", msg)

    def write_tf(self, topic: str, t_ns: int, transforms: Sequence[Transform]) -> None:
        def vec(a: np.ndarray, names: str) -> dict[str, float]:
            return {k: float(v) for k, v in zip(names, np.asarray(a, np.float64), strict=True)}

        if self.profile == "ros2":
            msg = {
                "transforms": [
                    {
                        "header": _header(t_ns, t.parent),
                        "child_frame_id": t.child,
                        "transform": {
                            "translation": vec(t.translation, "xyz"),
                            "rotation": vec(t.rotation_xyzw, "xyzw"),
                        },
                    }
                    for t in transforms
                ]
            }
            self.write_ros2(topic, t_ns, "tf2_msgs/msg/TFMessage", msg)
        else:
            items = [
                {
                    "parent_frame_id": t.parent,
                    "child_frame_id": t.child,
                    "translation": vec(t.translation, "xyz"),
                    "rotation": vec(t.rotation_xyzw, "xyzw"),
                }
                for t in transforms
            ]
            self._write_foxglove(topic, t_ns, "foxglove.FrameTransforms", {"transforms": items})

    def write_json(self, topic: str, t_ns: int, schema_name: str, payload: dict[str, Any]) -> None:
        """A JSON message (``message_encoding="json"``) with a ``jsonschema`` schema named ``schema_name``."""
        schema = json.dumps({"title": schema_name, "type": "object"}).encode()
        self.write_raw(
            topic,
            t_ns,
            json.dumps(payload, default=_json_default, separators=(",", ":")).encode(),
            schema_name=schema_name,
            schema_encoding="jsonschema",
            schema_data=schema,
            message_encoding="json",
        )

    def write_keypoints(self, topic: str, t_ns: int, keypoints: Keypoints) -> None:
        from app.constants import SCHEMA_KEYPOINTS

        self.write_json(topic, t_ns, SCHEMA_KEYPOINTS, keypoints_to_json(keypoints))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
