"""Message decoders: one factory per family (ROS 2 CDR, Foxglove protobuf, Foxglove JSON, the project's JSON).

Like ``mcap.decoder.DecoderFactory``, each factory's ``decoder_for(message_encoding, schema)`` returns ``None``
for "not mine". A :class:`TopicDecoder` turns a message's bytes straight into project data:

============  =====================================================================
kind          decoded value
============  =====================================================================
image         numpy array (RGB ``HxWx3 uint8``, mono ``HxW uint8``, ``uint16`` mm or ``float32`` m)
camera_info   :class:`pipelines.common.types.CameraModel`
joints        :class:`pipelines.common.types.JointState`
tf            ``tuple[Transform, ...]``
keypoints     :class:`pipelines.common.types.Keypoints`
json          ``dict`` (the JSON payload)
============  =====================================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from mcap.records import Schema

KIND_IMAGE = "image"
KIND_CAMERA_INFO = "camera_info"
KIND_JOINTS = "joints"
KIND_TF = "tf"
KIND_KEYPOINTS = "keypoints"
KIND_JSON = "json"


@dataclass(frozen=True)
class TopicDecoder:
    """Decodes every message of one channel. ``image_form`` is ``"compressed"``, ``"raw"`` or ``""``.

    For compressed images, ``encoded`` returns ``(format, image_bytes)`` without decoding the image, so
    a viewer can forward a recorded JPEG as it is.
    """

    kind: str
    decode: Callable[[bytes], Any]
    family: str
    image_form: str = ""
    encoded: Callable[[bytes], tuple[str, bytes]] | None = None


class DecoderFactoryLike(Protocol):
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> TopicDecoder | None: ...


def find_decoder(
    message_encoding: str, schema: Schema | None, facs: list[DecoderFactoryLike]
) -> TopicDecoder | str:
    """The decoder for a channel, or a one-line reason why there is none."""
    for fac in facs:
        try:
            dec = fac.decoder_for(message_encoding, schema)
        except Exception as e:  # a schema we recognise but cannot parse
            name = schema.name if schema else "(none)"
            return f"schema {name!r} cannot be parsed: {e}"
        if dec is not None:
            return dec
    if schema is None:
        return f"no schema and message encoding {message_encoding!r} has no decoder"
    return f"no decoder for schema {schema.name!r} (schema encoding {schema.encoding!r}, message encoding {message_encoding!r})"


def field(msg: Any, name: str, default: Any = None) -> Any:
    """A field of a decoded message, whether it is an object (CDR, protobuf) or a dict (JSON)."""
    if isinstance(msg, dict):
        return msg.get(name, default)
    return getattr(msg, name, default)
