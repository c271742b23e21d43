"""Random access to a recording: topics, stream roles, ``frame(i)`` and ``at(t_ns)``.

``Recording.open`` indexes the file once (see :mod:`app.recording.index`: summary and message indexes, no
decompression), works out which topic plays which role (colour, depth, camera info, joints, ...) from schemas
and names, and then decodes lazily: a frame decodes only the messages it returns, and decoded values are kept
in an LRU cache bounded in bytes, so memory stays flat however large the file is.

A message that cannot be decoded is reported as a :class:`RecordingError` naming file, topic and problem
(``warn_or_raise``: a warning during replay, an exception in strict mode); the frame still carries every
other stream, and every other message stays readable. An image whose header declares more pixels than the
limit (:func:`app.recording.decoders.images.max_image_pixels`) is refused before it is decoded, as an
:class:`~app.recording.errors.ImageTooLargeError` naming file, topic, message index and declared size.
"""

from __future__ import annotations

import logging
import re
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import Any

import numpy as np

from app.constants import (
    ROLE_CAMERA_INFO,
    ROLE_COLOR,
    ROLE_DEPTH,
    ROLE_DEPTH_CAMERA_INFO,
    ROLE_GT_BOX,
    ROLE_GT_JOINTS,
    ROLE_GT_OBJECT,
    ROLE_JOINTS,
    ROLE_KEYPOINTS,
    ROLE_TF,
    ROLES,
    SCHEMA_GT_BOX,
    SCHEMA_GT_OBJECT,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_GT_BOX,
    TOPIC_GT_JOINTS,
    TOPIC_GT_OBJECT,
    TOPIC_JOINTS,
    TOPIC_KEYPOINTS,
    TOPIC_TF,
)
from app.lru import ByteLRU
from app.recording.cameras import camera_key, cameras, same_camera
from app.recording.decoders import (
    KIND_CAMERA_INFO,
    KIND_IMAGE,
    KIND_JOINTS,
    KIND_JSON,
    KIND_KEYPOINTS,
    KIND_TF,
    TopicDecoder,
    find_decoder,
)
from app.recording.decoders.families import factories
from app.recording.decoders.images import image_header, to_color, to_depth_m
from app.recording.errors import DecodeError, ImageSizeError, ImageTooLargeError, RecordingError
from app.recording.index import McapIndex
from pipelines.common.errors import strict_mode, warn_or_raise
from pipelines.common.types import Frame

log = logging.getLogger(__name__)

# 128 MiB keeps a process that has filled its cache under ~250 MB resident (numpy + OpenCV + mcap take ~60 MB);
# INTERFACES.md first said 256 MiB, which measured 351 MB peak RSS in bench-recording.
DEFAULT_CACHE_BYTES = 128 << 20

# which decoder kinds can play which role
ROLE_KINDS: dict[str, tuple[str, ...]] = {
    ROLE_COLOR: (KIND_IMAGE,),
    ROLE_DEPTH: (KIND_IMAGE,),
    ROLE_CAMERA_INFO: (KIND_CAMERA_INFO,),
    ROLE_DEPTH_CAMERA_INFO: (KIND_CAMERA_INFO,),
    ROLE_JOINTS: (KIND_JOINTS,),
    ROLE_GT_JOINTS: (KIND_JOINTS,),
    ROLE_KEYPOINTS: (KIND_KEYPOINTS,),
    ROLE_TF: (KIND_TF,),
    ROLE_GT_BOX: (KIND_JSON,),
    ROLE_GT_OBJECT: (KIND_JSON,),
}
# role -> Frame field (the rest go to Frame.extras[role])
_FRAME_FIELDS = {
    ROLE_COLOR: "color",
    ROLE_DEPTH: "depth_m",
    ROLE_CAMERA_INFO: "camera",
    ROLE_DEPTH_CAMERA_INFO: "depth_camera",
    ROLE_JOINTS: "joints",
    ROLE_KEYPOINTS: "keypoints",
    ROLE_TF: "transforms",
}


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a recording. ``skip_reason`` is set (and ``role`` is ``None``) when it cannot be decoded."""

    name: str
    schema: str
    encoding: str  # message encoding: cdr, protobuf, json, ...
    message_count: int
    rate_hz: float
    start_ns: int
    end_ns: int
    role: str | None = None
    skip_reason: str | None = None
    schema_encoding: str = ""
    kind: str = ""  # decoder kind (image, camera_info, joints, tf, keypoints, json) or ""


class _Failure:
    """A cached decode failure, so a bad message is reported once and not decoded again and again."""

    __slots__ = ("error",)

    def __init__(self, error: RecordingError) -> None:
        self.error = error


def _common_prefix_len(a: str, b: str) -> int:
    pa, pb = a.strip("/").split("/"), b.strip("/").split("/")
    n = 0
    for x, y in zip(pa, pb, strict=False):
        if x != y:
            break
        n += 1
    return n


class Recording:
    """An opened recording; see the module docstring. Use :meth:`open` (also a context manager)."""

    def __init__(
        self, index: McapIndex, *, roles: dict[str, str] | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES
    ) -> None:
        self._index = index
        self.path: Path = index.path
        self.metadata: dict[str, dict[str, str]] = dict(index.metadata)
        self.problems: list[str] = list(index.problems)
        self.errors: deque[RecordingError] = deque(maxlen=100)  # decode errors met so far
        self._cache = ByteLRU(cache_bytes)
        self._decoders: dict[str, TopicDecoder] = {}
        self._channel_of: dict[str, int] = {}
        skip: dict[str, str] = {}
        facs = factories()
        for cid, ci in sorted(index.index.items()):
            topic = ci.channel.topic
            # several channels on one topic: keep the one with the most messages
            if topic in self._channel_of and len(ci) <= len(index.index[self._channel_of[topic]]):
                continue
            self._channel_of[topic] = cid
            dec = find_decoder(ci.channel.message_encoding, ci.schema, facs)
            if isinstance(dec, str):
                skip[topic] = dec
                self._decoders.pop(topic, None)
            else:
                skip.pop(topic, None)
                self._decoders[topic] = dec
        self.roles: dict[str, str] = self._assign_roles(roles or {})
        role_of = {t: r for r, t in self.roles.items()}
        self.topics: list[TopicInfo] = []
        for topic in sorted(self._channel_of):
            ci = index.index[self._channel_of[topic]]
            n = len(ci)
            t0 = int(ci.log_time_ns[0]) if n else 0
            t1 = int(ci.log_time_ns[-1]) if n else 0
            topic_dec = self._decoders.get(topic)
            self.topics.append(
                TopicInfo(
                    name=topic,
                    schema=ci.schema.name if ci.schema else "",
                    encoding=ci.channel.message_encoding,
                    message_count=n,
                    rate_hz=(n - 1) / ((t1 - t0) * 1e-9) if n > 1 and t1 > t0 else 0.0,
                    start_ns=t0,
                    end_ns=t1,
                    role=role_of.get(topic),
                    skip_reason=skip.get(topic),
                    schema_encoding=ci.schema.encoding if ci.schema else "",
                    kind=topic_dec.kind if topic_dec else "",
                )
            )
        tl_topic = self._timeline_topic()
        self.timeline_topic: str | None = tl_topic
        self.timeline_ns: np.ndarray = (
            index.index[self._channel_of[tl_topic]].log_time_ns.copy() if tl_topic else np.zeros(0, np.int64)
        )
        self.timeline_ns.setflags(write=False)
        with_msgs = [t for t in self.topics if t.message_count]
        self.start_ns: int = min((t.start_ns for t in with_msgs), default=0)
        self.end_ns: int = max((t.end_ns for t in with_msgs), default=0)
        self.duration_s: float = (self.end_ns - self.start_ns) * 1e-9

    # --- opening ------------------------------------------------------------------------------------
    @classmethod
    def open(
        cls, path: str | Path, *, roles: dict[str, str] | None = None, cache_bytes: int = DEFAULT_CACHE_BYTES
    ) -> Recording:
        """Open and index ``path``. ``roles`` maps role -> topic to override auto-detection (``""`` drops a role).

        ``cache_bytes`` bounds all caching: an eighth (at most 16 MiB, plenty for sequential playback, where
        every stream reads from the same few chunks) holds decompressed chunks, the rest decoded messages. Raises :class:`RecordingError` for a missing, unreadable or non-MCAP file; a truncated
        or partly corrupt file opens with what is readable (see :attr:`problems`).
        """
        chunk_bytes = min(cache_bytes // 8, 16 << 20)
        index = McapIndex(path, chunk_cache_bytes=chunk_bytes)
        try:
            rec = cls(index, roles=roles, cache_bytes=cache_bytes - chunk_bytes)
        except BaseException:
            index.close()
            raise
        for p in rec.problems:
            log.warning("%s: %s", rec.path, p)
        return rec

    def close(self) -> None:
        self._index.close()
        self._cache.clear()

    def __enter__(self) -> Recording:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def __len__(self) -> int:
        return int(self.timeline_ns.shape[0])

    def __repr__(self) -> str:
        return f"Recording({str(self.path)!r}, frames={len(self)}, roles={self.roles})"

    # --- roles --------------------------------------------------------------------------------------
    def _kind(self, topic: str) -> str:
        dec = self._decoders.get(topic)
        return dec.kind if dec else ""

    def _count(self, topic: str) -> int:
        return len(self._index.index[self._channel_of[topic]])

    def _schema_name(self, topic: str) -> str:
        s = self._index.index[self._channel_of[topic]].schema
        return s.name if s else ""

    def _looks_like_depth(self, topic: str) -> bool:
        name = topic.lower()
        if "depth" in name or "disparity" in name:
            return True
        if self._count(topic) == 0:
            return False
        try:  # no hint in the name: look at the first image
            img = self._decoders[topic].decode(self._index.message_data(self._channel_of[topic], 0)[1])
        except ImageSizeError as e:  # refused unread: say so once, where `info` and the dashboard show it
            self.problems.append(f"topic {topic}: {self._error(topic, 0, e).problem}")
            return False
        except (DecodeError, RecordingError):
            return False
        return bool(img.ndim == 2 and img.dtype in (np.uint16, np.float32))

    def _first_camera_info(self, topic: str) -> Any:
        """The first CameraInfo of ``topic`` (a ``CameraModel``), or ``None`` when it cannot be read."""
        if not self._count(topic):
            return None
        try:
            return self._decoders[topic].decode(self._index.message_data(self._channel_of[topic], 0)[1])
        except (DecodeError, RecordingError, ValueError):
            return None

    def cameras(self) -> list[Any]:
        """The recording's cameras (:func:`app.recording.cameras.cameras`): each one's colour, depth and
        CameraInfo topics, by name (``hand``, ``frontleft``)."""
        images = {t: self._looks_like_depth(t) for t, d in self._decoders.items() if d.kind == KIND_IMAGE}
        infos = [t for t, d in self._decoders.items() if d.kind == KIND_CAMERA_INFO]
        return cameras(images, infos)

    def _assign_roles(self, overrides: dict[str, str]) -> dict[str, str]:
        roles: dict[str, str] = {}
        dropped: set[str] = set()
        for role, topic in overrides.items():
            if role not in ROLES:
                raise RecordingError(self.path, f"unknown role {role!r}; valid: {', '.join(ROLES)}")
            if not topic:
                dropped.add(role)
                continue
            if topic not in self._channel_of:
                raise RecordingError(
                    self.path, f"role {role!r} names a topic that is not in the recording", topic=topic
                )
            kind = self._kind(topic)
            if kind not in ROLE_KINDS[role]:
                what = f"a {kind} topic" if kind else "a topic that cannot be decoded"
                raise RecordingError(
                    self.path,
                    f"role {role!r} needs {'/'.join(ROLE_KINDS[role])} messages; this is {what} "
                    f"(schema {self._schema_name(topic)!r})",
                    topic=topic,
                )
            roles[role] = topic

        used = set(roles.values())

        def free(kind: str) -> list[str]:
            return sorted(
                t for t, d in self._decoders.items() if d.kind == kind and t not in used and self._count(t)
            )

        def pick(role: str, candidates: list[str], score: Any) -> None:
            if role in roles or role in dropped or not candidates:
                return
            best = max(candidates, key=lambda t: (score(t), self._count(t), t))
            roles[role] = best
            used.add(best)

        images = free(KIND_IMAGE)
        depth_like = {t: self._looks_like_depth(t) for t in images}

        def color_score(t: str) -> int:
            words = re.split(r"[/_\-.]", t.lower())
            return (
                100 * (t == TOPIC_COLOR)
                + 10 * any(w in ("color", "colour", "rgb") for w in words)
                - 5 * any(w in ("mono", "ir", "gray", "grey") or w.startswith("infra") for w in words)
                + 2 * (self._decoders[t].image_form == "compressed")
            )

        pick(ROLE_COLOR, [t for t in images if not depth_like[t]], color_score)
        color = roles.get(ROLE_COLOR, "")
        # depth and the CameraInfo come from the colour's camera (app.recording.cameras), never another
        # (same camera key, or CameraInfo registered to the colour's); a stream whose key is no other
        # colour stream's camera goes with the colour too (one camera, oddly named topics)
        camera_infos = {t: self._first_camera_info(t) for t in free(KIND_CAMERA_INFO)}
        others = {camera_key(t) for t in images if not depth_like[t]} - {camera_key(color)}

        def colour_camera(t: str) -> bool:
            return not color or same_camera(t, color, camera_infos) or camera_key(t) not in others

        pick(
            ROLE_DEPTH,
            [t for t in free(KIND_IMAGE) if depth_like.get(t, False) and colour_camera(t)],
            lambda t: 100 * (t == TOPIC_DEPTH) + 5 * ("aligned" in t.lower()) + _common_prefix_len(t, color),
        )
        depth = roles.get(ROLE_DEPTH, "")
        infos = free(KIND_CAMERA_INFO)
        pick(
            ROLE_DEPTH_CAMERA_INFO,
            [t for t in infos if "depth" in t.lower() and (same_camera(t, depth) or colour_camera(t))]
            if depth
            else [],
            lambda t: 100 * (t == TOPIC_DEPTH_INFO) + _common_prefix_len(t, depth),
        )
        pick(
            ROLE_CAMERA_INFO,
            [t for t in free(KIND_CAMERA_INFO) if colour_camera(t)],
            lambda t: (
                100 * (t == TOPIC_COLOR_INFO) + 10 * _common_prefix_len(t, color) - 5 * ("depth" in t.lower())
            ),
        )

        def is_gt(t: str) -> bool:
            return t == TOPIC_GT_JOINTS or "gt" in t.lower().strip("/").split("/")

        joints = free(KIND_JOINTS)
        pick(ROLE_GT_JOINTS, [t for t in joints if is_gt(t)], lambda t: 100 * (t == TOPIC_GT_JOINTS))
        pick(ROLE_JOINTS, [t for t in free(KIND_JOINTS) if not is_gt(t)], lambda t: 100 * (t == TOPIC_JOINTS))
        pick(ROLE_KEYPOINTS, free(KIND_KEYPOINTS), lambda t: 100 * (t == TOPIC_KEYPOINTS))
        pick(ROLE_TF, free(KIND_TF), lambda t: 100 * (t == TOPIC_TF) + 10 * (t.rstrip("/").endswith("/tf")))
        jsons = free(KIND_JSON)
        pick(
            ROLE_GT_BOX,
            [t for t in jsons if self._schema_name(t) == SCHEMA_GT_BOX or t == TOPIC_GT_BOX],
            lambda t: 100 * (t == TOPIC_GT_BOX),
        )
        pick(
            ROLE_GT_OBJECT,
            [t for t in free(KIND_JSON) if self._schema_name(t) == SCHEMA_GT_OBJECT or t == TOPIC_GT_OBJECT],
            lambda t: 100 * (t == TOPIC_GT_OBJECT),
        )
        return {r: roles[r] for r in ROLES if r in roles}

    def _timeline_topic(self) -> str | None:
        for role in (ROLE_COLOR, ROLE_DEPTH):
            if role in self.roles:
                return self.roles[role]
        candidates = [t for t in self.roles.values() if self._count(t)]
        if not candidates:
            candidates = [t for t in self._decoders if self._count(t)]
        return max(candidates, key=lambda t: (self._count(t), t)) if candidates else None

    # --- access -------------------------------------------------------------------------------------
    def topic(self, name: str) -> TopicInfo:
        for t in self.topics:
            if t.name == name:
                return t
        raise RecordingError(self.path, "no such topic in the recording", topic=name)

    def _channel(self, topic: str) -> int:
        if topic not in self._channel_of:
            raise RecordingError(self.path, "no such topic in the recording", topic=topic)
        return self._channel_of[topic]

    def _slot(self, topic: str, i: int) -> tuple[int, int, int]:
        """``(channel id, index, log_time_ns)`` of message ``i`` of ``topic`` (negative ``i`` from the end)."""
        cid = self._channel(topic)
        n = len(self._index.index[cid])
        if not -n <= i < n:
            raise IndexError(f"{self.path} [topic {topic}]: message {i} out of range (0..{n - 1})")
        i %= n
        return cid, i, int(self._index.index[cid].log_time_ns[i])

    def log_times(self, topic: str) -> np.ndarray:
        """Log times (int64 ns, ascending) of every message of ``topic``."""
        return self._index.index[self._channel(topic)].log_time_ns

    def message(self, topic: str, i: int, *, role: str | None = None) -> tuple[int, Any]:
        """``(log_time_ns, decoded)`` of message ``i`` of ``topic``; raises RecordingError if it cannot be decoded.

        With ``role`` the value is shaped for that role (colour -> RGB uint8, depth -> float32 metres).
        """
        cid, i, t_ns = self._slot(topic, i)
        value = self._decoded(topic, cid, i, role)
        if isinstance(value, _Failure):
            raise value.error
        return t_ns, value

    def encoded_image(self, topic: str, i: int) -> tuple[int, str, bytes] | None:
        """``(log_time_ns, format, data)`` of message ``i`` of a compressed-image topic, the image bytes
        exactly as recorded (no image decode); ``None`` for raw-image and non-image topics.

        Raises RecordingError when the message itself cannot be parsed.
        """
        self._channel(topic)  # an unknown topic is an error, a non-image one is None
        dec = self._decoders.get(topic)
        if dec is None or dec.encoded is None:
            return None
        cid, i, t_ns = self._slot(topic, i)
        try:
            _, data = self._index.message_data(cid, i)
            fmt, image = dec.encoded(data)
            if "compresseddepth" not in fmt.lower():
                image_header(image)  # what a browser would decode is held to the same pixel limit
        except DecodeError as e:
            raise self._error(topic, i, e) from None
        return t_ns, fmt, image

    def _error(self, topic: str, i: int, e: DecodeError | RecordingError) -> RecordingError:
        """The one-line error for message ``i`` of ``topic``: file, topic, index, time and problem."""
        cid = self._channel_of[topic]
        t_ns = int(self._index.index[cid].log_time_ns[i])
        problem = f"message {i} (t={t_ns} ns): {e.problem if isinstance(e, RecordingError) else e}"
        if isinstance(e, ImageSizeError):
            return ImageTooLargeError(
                self.path, problem, topic=topic, index=i, width=e.width, height=e.height, limit=e.limit
            )
        return RecordingError(self.path, problem, topic=topic)

    def _decoded(self, topic: str, cid: int, i: int, role: str | None) -> Any:
        shape = role if role in (ROLE_COLOR, ROLE_DEPTH) else ""
        key = (cid, i, shape)
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        dec = self._decoders.get(topic)
        try:
            if dec is None:
                reason = next((t.skip_reason for t in getattr(self, "topics", []) if t.name == topic), None)
                raise DecodeError(reason or "topic cannot be decoded")
            _, data = self._index.message_data(cid, i)
            value = dec.decode(data)
            if shape == ROLE_COLOR:
                value = to_color(value)
            elif shape == ROLE_DEPTH:
                value = to_depth_m(value)
        except (DecodeError, RecordingError) as e:
            failure = _Failure(self._error(topic, i, e))
            self._cache.put(key, failure, 256)
            return failure
        self._cache.put(key, value)
        return value

    def _report(self, failure: _Failure) -> None:
        """Raise in strict mode; else warn, once per bad message (replay meets the same one again and again)."""
        first = not any(e is failure.error for e in self.errors)
        if first:
            self.errors.append(failure.error)
        if first or strict_mode():
            warn_or_raise(failure.error)

    def _frame(self, index: int, t_ns: int, exact: dict[str, int]) -> Frame:
        values: dict[str, Any] = {}
        extras: dict[str, Any] = {}
        errors: dict[str, str] = {}
        for role, topic in self.roles.items():
            cid = self._channel_of[topic]
            ci = self._index.index[cid]
            j = exact.get(role)
            if j is None:
                j = int(np.searchsorted(ci.log_time_ns, t_ns, side="right")) - 1
            if j < 0:
                continue
            value = self._decoded(topic, cid, j, role)
            if isinstance(value, _Failure):
                errors[role] = value.error.problem
                self._report(value)
                continue
            if role in _FRAME_FIELDS:
                values[_FRAME_FIELDS[role]] = value
            else:
                extras[role] = value
        if errors:
            extras["errors"] = MappingProxyType(errors)
        return Frame(index=index, t_ns=int(t_ns), extras=MappingProxyType(extras), **values)

    def frame(self, i: int) -> Frame:
        """Frame ``i`` of the timeline: its colour message, and for every other stream the latest message at or
        before ``timeline_ns[i]``. Negative ``i`` counts from the end."""
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"{self.path}: frame {i} out of range (recording has {n} frames)")
        i %= n
        exact = {r: i for r, t in self.roles.items() if t == self.timeline_topic}
        return self._frame(i, int(self.timeline_ns[i]), exact)

    def index_at(self, t_ns: int) -> int:
        """The frame number of the latest timeline frame at or before ``t_ns`` (-1 before the first)."""
        return int(np.searchsorted(self.timeline_ns, int(t_ns), side="right")) - 1

    def at(self, t_ns: int) -> Frame:
        """For each stream, its latest message at or before ``t_ns`` (a stream with none yet is ``None``).

        ``Frame.index`` is the frame number of the latest timeline frame at or before ``t_ns``, -1 before the first.
        """
        return self._frame(self.index_at(t_ns), int(t_ns), {})

    def messages(self, role: str) -> Iterator[tuple[int, Any]]:
        """``(log_time_ns, decoded)`` for every message of the topic playing ``role``, in log-time order.

        A message that cannot be decoded is reported (``warn_or_raise``) and skipped.
        """
        topic = self.roles.get(role)
        if topic is None:
            raise RecordingError(
                self.path, f"no topic plays role {role!r} (roles: {', '.join(self.roles) or 'none'})"
            )
        cid = self._channel_of[topic]
        times = self._index.index[cid].log_time_ns
        for j in range(len(times)):
            value = self._decoded(topic, cid, j, role)
            if isinstance(value, _Failure):
                self._report(value)
                continue
            yield int(times[j]), value

    @property
    def cache_nbytes(self) -> int:
        """Bytes held by the decoded-message cache (the chunk cache holds at most an eighth of cache_bytes more)."""
        return self._cache.nbytes

    @property
    def indexed_by(self) -> str:
        """``"summary"`` (fast path) or ``"scan"`` (no usable summary: truncated or summary-less file)."""
        return self._index.indexed_by
