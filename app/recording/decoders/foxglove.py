"""Foxglove schemas (``foxglove.CompressedImage``, ``RawImage``, ``CameraCalibration``, ``FrameTransform(s)``)
in protobuf and JSON encodings.

The protobuf decoder builds message classes from the FileDescriptorSet stored in each file's schema record,
as any MCAP reader must. For writing (tests, exports) this module also holds the Foxglove ``.proto``
definitions, written out field by field from the published schemas (``foxglove-schemas-protobuf`` itself
needs protobuf 5, and this project is held at protobuf 4 by mediapipe).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2
from mcap.records import Schema

from app.recording.decoders import KIND_CAMERA_INFO, KIND_IMAGE, KIND_TF, TopicDecoder, field
from app.recording.decoders.common import as_bytes, camera_model, encoded_image, transform
from app.recording.decoders.images import compressed_to_array, raw_to_array
from app.recording.errors import DecodeError

_F = descriptor_pb2.FieldDescriptorProto
_TS = ".google.protobuf.Timestamp"
_OPT, _REP = _F.LABEL_OPTIONAL, _F.LABEL_REPEATED
# file -> (message, dependencies, [(field, number, type, label, type_name)]), as published by Foxglove
_PROTO_FILES: dict[str, tuple[str, tuple[str, ...], list[tuple[str, int, int, int, str]]]] = {
    "foxglove/Vector3.proto": (
        "Vector3",
        (),
        [
            ("x", 1, _F.TYPE_DOUBLE, _OPT, ""),
            ("y", 2, _F.TYPE_DOUBLE, _OPT, ""),
            ("z", 3, _F.TYPE_DOUBLE, _OPT, ""),
        ],
    ),
    "foxglove/Quaternion.proto": (
        "Quaternion",
        (),
        [
            ("x", 1, _F.TYPE_DOUBLE, _OPT, ""),
            ("y", 2, _F.TYPE_DOUBLE, _OPT, ""),
            ("z", 3, _F.TYPE_DOUBLE, _OPT, ""),
            ("w", 4, _F.TYPE_DOUBLE, _OPT, ""),
        ],
    ),
    "foxglove/CompressedImage.proto": (
        "CompressedImage",
        ("google/protobuf/timestamp.proto",),
        [
            ("timestamp", 1, _F.TYPE_MESSAGE, _OPT, _TS),
            ("frame_id", 4, _F.TYPE_STRING, _OPT, ""),
            ("data", 2, _F.TYPE_BYTES, _OPT, ""),
            ("format", 3, _F.TYPE_STRING, _OPT, ""),
        ],
    ),
    "foxglove/RawImage.proto": (
        "RawImage",
        ("google/protobuf/timestamp.proto",),
        [
            ("timestamp", 1, _F.TYPE_MESSAGE, _OPT, _TS),
            ("frame_id", 7, _F.TYPE_STRING, _OPT, ""),
            ("width", 2, _F.TYPE_FIXED32, _OPT, ""),
            ("height", 3, _F.TYPE_FIXED32, _OPT, ""),
            ("encoding", 4, _F.TYPE_STRING, _OPT, ""),
            ("step", 5, _F.TYPE_FIXED32, _OPT, ""),
            ("data", 6, _F.TYPE_BYTES, _OPT, ""),
        ],
    ),
    "foxglove/CameraCalibration.proto": (
        "CameraCalibration",
        ("google/protobuf/timestamp.proto",),
        [
            ("timestamp", 1, _F.TYPE_MESSAGE, _OPT, _TS),
            ("frame_id", 9, _F.TYPE_STRING, _OPT, ""),
            ("width", 2, _F.TYPE_FIXED32, _OPT, ""),
            ("height", 3, _F.TYPE_FIXED32, _OPT, ""),
            ("distortion_model", 4, _F.TYPE_STRING, _OPT, ""),
            ("D", 5, _F.TYPE_DOUBLE, _REP, ""),
            ("K", 6, _F.TYPE_DOUBLE, _REP, ""),
            ("R", 7, _F.TYPE_DOUBLE, _REP, ""),
            ("P", 8, _F.TYPE_DOUBLE, _REP, ""),
        ],
    ),
    "foxglove/FrameTransform.proto": (
        "FrameTransform",
        ("foxglove/Quaternion.proto", "foxglove/Vector3.proto", "google/protobuf/timestamp.proto"),
        [
            ("timestamp", 1, _F.TYPE_MESSAGE, _OPT, _TS),
            ("parent_frame_id", 2, _F.TYPE_STRING, _OPT, ""),
            ("child_frame_id", 3, _F.TYPE_STRING, _OPT, ""),
            ("translation", 4, _F.TYPE_MESSAGE, _OPT, ".foxglove.Vector3"),
            ("rotation", 5, _F.TYPE_MESSAGE, _OPT, ".foxglove.Quaternion"),
        ],
    ),
    "foxglove/FrameTransforms.proto": (
        "FrameTransforms",
        ("foxglove/FrameTransform.proto",),
        [("transforms", 1, _F.TYPE_MESSAGE, _REP, ".foxglove.FrameTransform")],
    ),
}


def _file_proto(name: str) -> descriptor_pb2.FileDescriptorProto:
    if name == "google/protobuf/timestamp.proto":
        fdp = descriptor_pb2.FileDescriptorProto()
        timestamp_pb2.DESCRIPTOR.CopyToProto(fdp)
        return fdp
    message, deps, fields = _PROTO_FILES[name]
    fdp = descriptor_pb2.FileDescriptorProto(
        name=name, package="foxglove", syntax="proto3", dependency=list(deps)
    )
    mt = fdp.message_type.add(name=message)
    for fname, number, ftype, label, type_name in fields:
        f = mt.field.add(name=fname, number=number, type=ftype, label=label)  # type: ignore[arg-type]
        if type_name:
            f.type_name = type_name
    return fdp


def _closure(name: str, out: list[str]) -> None:
    deps = () if name == "google/protobuf/timestamp.proto" else _PROTO_FILES[name][1]
    for d in deps:
        _closure(d, out)
    if name not in out:
        out.append(name)


@cache
def file_descriptor_set(type_name: str) -> bytes:
    """Serialized FileDescriptorSet for ``foxglove.<Type>`` and its dependencies (the MCAP schema data)."""
    short = type_name.removeprefix("foxglove.")
    files: list[str] = []
    _closure(f"foxglove/{short}.proto", files)
    fds = descriptor_pb2.FileDescriptorSet()
    for f in files:
        fds.file.append(_file_proto(f))
    return fds.SerializeToString()


def _classes_from_fds(data: bytes) -> tuple[descriptor_pool.DescriptorPool, Callable[[str], Any]]:
    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    added: set[str] = set()
    while pending:  # add files in dependency order, whatever order the set lists them in
        progress = False
        for fdp in list(pending):
            if all(d in added for d in fdp.dependency):
                pool.Add(fdp)
                added.add(fdp.name)
                pending.remove(fdp)
                progress = True
        if not progress:
            missing = sorted({d for f in pending for d in f.dependency if d not in added})
            raise DecodeError(f"FileDescriptorSet lacks dependencies {missing}")

    def get(name: str) -> Any:
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))

    return pool, get


@cache
def message_class(type_name: str) -> Any:
    """The protobuf class of ``foxglove.<Type>`` built from :func:`file_descriptor_set` (for writers)."""
    _, get = _classes_from_fds(file_descriptor_set(type_name))
    return get(type_name)


# --- JSON schemas (schema encoding "jsonschema"), enough for Foxglove to recognise the type ----------
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC = {k: {"type": "number"} for k in "xyz"}
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.CompressedImage": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
    "foxglove.RawImage": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "encoding": {"type": "string"},
        "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"},
    },
    "foxglove.CameraCalibration": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "width": {"type": "integer"},
        "height": {"type": "integer"},
        "distortion_model": {"type": "string"},
        **{k: {"type": "array", "items": {"type": "number"}} for k in ("D", "K", "R", "P")},
    },
    "foxglove.FrameTransform": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": {"type": "object", "properties": _VEC},
        "rotation": {"type": "object", "properties": {**_VEC, "w": {"type": "number"}}},
    },
}
JSON_SCHEMAS["foxglove.FrameTransforms"] = {
    "transforms": {
        "type": "array",
        "items": {"type": "object", "properties": JSON_SCHEMAS["foxglove.FrameTransform"]},
    }
}


def json_schema(type_name: str) -> bytes:
    props = JSON_SCHEMAS[type_name]
    return json.dumps({"title": type_name, "type": "object", "properties": props}).encode()


# --- interpreters (fields by name work on protobuf objects and JSON dicts alike) ----------------------
def _compressed(m: Any) -> Any:
    return compressed_to_array(str(field(m, "format", "")), as_bytes(field(m, "data")))


def _raw(m: Any) -> Any:
    return raw_to_array(
        width=int(field(m, "width", 0)),
        height=int(field(m, "height", 0)),
        encoding=str(field(m, "encoding", "")),
        step=int(field(m, "step", 0)),
        data=as_bytes(field(m, "data")),
    )


def _calibration(m: Any) -> Any:
    return camera_model(
        width=field(m, "width", 0),
        height=field(m, "height", 0),
        K=field(m, "K"),
        D=field(m, "D"),
        distortion_model=field(m, "distortion_model", ""),
        frame_id=field(m, "frame_id", ""),
    )


def _one_transform(t: Any) -> Any:
    return transform(
        field(t, "parent_frame_id"), field(t, "child_frame_id"), field(t, "translation"), field(t, "rotation")
    )


FOXGLOVE_TYPES: dict[str, tuple[str, Callable[[Any], Any], str]] = {
    "foxglove.CompressedImage": (KIND_IMAGE, _compressed, "compressed"),
    "foxglove.RawImage": (KIND_IMAGE, _raw, "raw"),
    "foxglove.CameraCalibration": (KIND_CAMERA_INFO, _calibration, ""),
    "foxglove.FrameTransform": (KIND_TF, lambda m: (_one_transform(m),), ""),
    "foxglove.FrameTransforms": (
        KIND_TF,
        lambda m: tuple(_one_transform(t) for t in field(m, "transforms", [])),
        "",
    ),
}


def _wrap(
    schema_name: str, parse: Callable[[bytes], Any], interpret: Callable[[Any], Any]
) -> Callable[[bytes], Any]:
    def decode(data: bytes) -> Any:
        try:
            msg = parse(data)
        except Exception as e:
            raise DecodeError(f"payload of {len(data)} bytes does not parse as {schema_name}: {e}") from None
        try:
            return interpret(msg)
        except DecodeError:
            raise
        except Exception as e:
            raise DecodeError(f"{schema_name} message is malformed: {type(e).__name__}: {e}") from None

    return decode


class FoxgloveProtobufFactory:
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> TopicDecoder | None:
        if message_encoding != "protobuf" or schema is None or schema.name not in FOXGLOVE_TYPES:
            return None
        kind, interpret, form = FOXGLOVE_TYPES[schema.name]
        _, get = _classes_from_fds(schema.data)
        cls = get(schema.name)
        encoded = _wrap(schema.name, cls.FromString, encoded_image) if form == "compressed" else None
        return TopicDecoder(
            kind, _wrap(schema.name, cls.FromString, interpret), "foxglove-protobuf", form, encoded
        )


class FoxgloveJsonFactory:
    def decoder_for(self, message_encoding: str, schema: Schema | None) -> TopicDecoder | None:
        if message_encoding != "json" or schema is None or schema.name not in FOXGLOVE_TYPES:
            return None
        kind, interpret, form = FOXGLOVE_TYPES[schema.name]
        encoded = _wrap(schema.name, json.loads, encoded_image) if form == "compressed" else None
        return TopicDecoder(kind, _wrap(schema.name, json.loads, interpret), "foxglove-json", form, encoded)
