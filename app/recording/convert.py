"""ROS 1 ``.bag`` files and ROS 2 bag folders -> MCAP with ROS 2 schemas, through ``rosbags``.

Every message is converted to ROS 2 CDR against the ROS 2 Humble definitions (ROS 1 headers lose ``seq``,
the rest maps field by field, as ``rosbags-convert`` does); types Humble does not know are carried over
from the bag's own definitions. Log times are the bag's receive times.
"""

from __future__ import annotations

import contextlib
import io
import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

from app.recording.errors import RecordingError
from app.recording.writer import RecordingWriter

log = logging.getLogger(__name__)


@dataclass
class ConvertStats:
    messages: int = 0
    topics: dict[str, int] = field(default_factory=dict)  # topic -> message count
    msgtypes: dict[str, str] = field(default_factory=dict)  # topic -> ROS 2 type name
    bad_calibration: dict[str, int] = field(default_factory=dict)  # topic -> messages with NaN/inf K or D


def convert_bag(
    src: str | Path,
    out: str | Path,
    *,
    topics: Iterable[str] | None = None,
    chunk_size: int = 1 << 20,
) -> ConvertStats:
    """Convert ``src`` (ROS 1 ``.bag`` or ROS 2 bag folder) to the MCAP file ``out``; returns counts."""
    from rosbags.convert.converter import generate_message_converter
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    src = Path(src)
    out = Path(out)
    if not src.exists():
        raise RecordingError(src, "no such file or folder")
    if src.resolve() == out.resolve():
        raise RecordingError(out, "output would overwrite the input")
    wanted = set(topics) if topics is not None else None
    dst = get_typestore(Stores.ROS2_HUMBLE)
    stats = ConvertStats()
    try:
        reader_cm = AnyReader([src])
        reader = reader_cm.__enter__()
    except Exception as e:
        raise RecordingError(src, f"cannot read as a ROS bag: {type(e).__name__}: {e}") from None
    tmp = out.with_name(out.name + ".partial")
    try:
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if wanted is not None and (missing := wanted - {c.topic for c in conns}):
            raise RecordingError(src, f"topics not in the bag: {', '.join(sorted(missing))}")
        converters: dict[str, Callable[[bytes | memoryview], memoryview]] = {}
        msgdefs: dict[str, bytes] = {}
        cache: dict[str, object] = {}
        for c in conns:
            if c.msgtype in converters:
                continue
            if c.msgtype not in dst.fielddefs:
                typs = get_types_from_msg(
                    reader.typestore.generate_msgdef(c.msgtype, ros_version=2)[0], c.msgtype
                )
                typs.pop("std_msgs/msg/Header", None)
                dst.register(typs)
            with contextlib.redirect_stdout(io.StringIO()):  # rosbags prints "will be migrated" notes
                converters[c.msgtype] = generate_message_converter(
                    reader.typestore, dst, c.msgtype, c.msgtype, cache, src_is2=reader.is2, dst_is2=True
                )
            msgdefs[c.msgtype] = dst.generate_msgdef(c.msgtype, ros_version=2)[0].encode()
        bad_calibration: dict[str, int] = {}
        with RecordingWriter(tmp, chunk_size=chunk_size) as w:
            for conn, t_ns, raw in reader.messages(connections=conns):
                try:
                    data = bytes(converters[conn.msgtype](raw))
                except Exception as e:
                    raise RecordingError(
                        src,
                        f"message at t={t_ns} ns cannot be converted: {type(e).__name__}: {e}",
                        topic=conn.topic,
                    ) from None
                w.write_raw(
                    conn.topic,
                    t_ns,
                    data,
                    schema_name=conn.msgtype,
                    schema_encoding="ros2msg",
                    schema_data=msgdefs[conn.msgtype],
                    message_encoding="cdr",
                )
                if conn.msgtype in CALIBRATION_TYPES and not _finite_calibration(dst, data, conn.msgtype):
                    bad_calibration[conn.topic] = bad_calibration.get(conn.topic, 0) + 1
                stats.messages += 1
                stats.topics[conn.topic] = stats.topics.get(conn.topic, 0) + 1
                stats.msgtypes[conn.topic] = conn.msgtype
        tmp.replace(out)
        for topic, n in sorted(bad_calibration.items()):
            # copied as they are (a conversion is faithful); readers refuse them, so say it now
            log.warning(
                "%s [topic %s]: %d camera calibration message%s hold NaN or infinity in K or D; copied "
                "unchanged, and readers of %s will refuse them",
                src,
                topic,
                n,
                "" if n == 1 else "s",
                out,
            )
            stats.bad_calibration[topic] = n
    except RecordingError:
        tmp.unlink(missing_ok=True)
        raise
    except Exception as e:
        tmp.unlink(missing_ok=True)
        raise RecordingError(src, f"conversion failed: {type(e).__name__}: {e}") from None
    except BaseException:  # Ctrl-C: no half-written file either
        tmp.unlink(missing_ok=True)
        raise
    finally:
        reader_cm.__exit__(None, None, None)
    return stats


CALIBRATION_TYPES = ("sensor_msgs/msg/CameraInfo",)


def _finite_calibration(typestore: object, data: bytes, msgtype: str) -> bool:
    import numpy as np

    try:
        msg = typestore.deserialize_cdr(data, msgtype)  # type: ignore[attr-defined]
    except Exception:  # noqa: BLE001 - a message rosbags just converted; if it cannot read it, say nothing
        return True
    return bool(
        np.all(np.isfinite(np.asarray(msg.k, np.float64)))
        and np.all(np.isfinite(np.asarray(msg.d, np.float64)))
    )
