"""ROS 2 CDR messages (schema encoding ``ros2msg``), decoded with ``mcap_ros2``'s dynamic decoders."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from mcap.records import Schema
from mcap_ros2._dynamic import generate_dynamic
from mcap_ros2._vendor.rosidl_adapter import parser as _rosidl_parser

from app.recording.decoders import (
    KIND_CAMERA_INFO,
    KIND_IMAGE,
    KIND_JOINTS,
    KIND_TF,
    TopicDecoder,
    field,
)
from app.recording.decoders.common import as_bytes, camera_model, encoded_image, joint_state, transform
from app.recording.decoders.images import compressed_to_array, raw_to_array
from app.recording.errors import DecodeError

# The vendored rosidl parser prints "Error with: ..." on stderr before it raises for a schema line it cannot
# read. The error it raises says the same and reaches the user as one line; the print would be a second.
_rosidl_parser.print = lambda *args, **kwargs: None  # type: ignore[attr-defined]


def _image(m: Any) -> Any:
    return raw_to_array(
        width=int(m.width),
        height=int(m.height),
        encoding=str(m.encoding),
        step=int(m.step),
        data=as_bytes(m.data),
        is_bigendian=bool(m.is_bigendian),
    )


def _compressed(m: Any) -> Any:
    return compressed_to_array(str(m.format), as_bytes(m.data))


def _camera_info(m: Any) -> Any:
    # ROS 2 spells the arrays in lower case; accept the ROS 1 spelling from hand-written schemas too
    return camera_model(
        width=m.width,
        height=m.height,
        K=field(m, "k", field(m, "K")),
        D=field(m, "d", field(m, "D")),
        distortion_model=m.distortion_model,
        frame_id=m.header.frame_id,
    )


def _joint_state(m: Any) -> Any:
    return joint_state(m.name, m.position, m.velocity)


def _tf(m: Any) -> Any:
    return tuple(
        transform(t.header.frame_id, t.child_frame_id, t.transform.translation, t.transform.rotation)
        for t in m.transforms
    )


# schema name (without "/msg/") -> (kind, interpreter, image form)
ROS2_TYPES: dict[str, tuple[str, Callable[[Any], Any], str]] = {
    "sensor_msgs/Image": (KIND_IMAGE, _image, "raw"),
    "sensor_msgs/CompressedImage": (KIND_IMAGE, _compressed, "compressed"),
    "sensor_msgs/CameraInfo": (KIND_CAMERA_INFO, _camera_info, ""),
    "sensor_msgs/JointState": (KIND_JOINTS, _joint_state, ""),
    "tf2_msgs/TFMessage": (KIND_TF, _tf, ""),
}


def normalize_type(name: str) -> str:
    return name.replace("/msg/", "/")


class Ros2Factory:
    """ROS 2 ``cdr`` messages whose ``ros2msg`` schema is one of :data:`ROS2_TYPES`."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> TopicDecoder | None:
        if message_encoding != "cdr" or schema is None:
            return None
        entry = ROS2_TYPES.get(normalize_type(schema.name))
        if entry is None:
            return None
        if schema.encoding != "ros2msg":
            raise DecodeError(f"schema encoding {schema.encoding!r} is not supported (only ros2msg)")
        kind, interpret, form = entry
        types = generate_dynamic(schema.name, schema.data.decode())  # type: ignore[no-untyped-call]
        cdr = types[schema.name]

        def decoder(interpret: Callable[[Any], Any]) -> Callable[[bytes], Any]:
            def decode(data: bytes) -> Any:
                try:
                    msg = cdr(data)
                except Exception as e:
                    raise DecodeError(
                        f"CDR payload of {len(data)} bytes does not decode as {schema.name}: {e}"
                    ) from None
                try:
                    return interpret(msg)
                except DecodeError:
                    raise
                except Exception as e:
                    raise DecodeError(
                        f"{schema.name} message is malformed: {type(e).__name__}: {e}"
                    ) from None

            return decode

        return TopicDecoder(
            kind=kind,
            decode=decoder(interpret),
            family="ros2",
            image_form=form,
            encoded=decoder(encoded_image) if form == "compressed" else None,
        )
