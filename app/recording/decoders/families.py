"""The decoder families, in the order a channel's decoder is looked for (see :func:`find_decoder`)."""

from __future__ import annotations

from app.recording.decoders import DecoderFactoryLike
from app.recording.decoders.foxglove import FoxgloveJsonFactory, FoxgloveProtobufFactory
from app.recording.decoders.project import ProjectJsonFactory
from app.recording.decoders.ros2 import Ros2Factory


def factories() -> list[DecoderFactoryLike]:
    """One factory per family: ROS 2 CDR, Foxglove protobuf, Foxglove JSON, the project's JSON."""
    return [Ros2Factory(), FoxgloveProtobufFactory(), FoxgloveJsonFactory(), ProjectJsonFactory()]
