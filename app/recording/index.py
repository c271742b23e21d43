"""A per-channel timestamp index over an MCAP file, and random access to one message by its position.

Opening reads only the summary section and each chunk's MessageIndex records (small, uncompressed, right
after each chunk), so indexing a 1 GB file touches a few hundred kilobytes. Files without a usable summary
(a recorder that crashed, a truncated copy) are indexed by one sequential scan that decompresses one chunk
at a time and stops cleanly at the first unreadable record; what was read stays usable.

Reading a message decompresses just the chunk that holds it (decompressed chunks are kept in a byte-bounded
LRU cache) or, for uncompressed chunks, reads the message's bytes straight from the file.
"""

from __future__ import annotations

import io
import logging
import os
import struct
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Header, Metadata, Schema

from app.lru import ByteLRU
from app.recording.errors import RecordingError

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_U64 = struct.Struct("<Q")
_MSG_HEADER = struct.Struct("<HIQQ")  # channel_id, sequence, log_time, publish_time
_RECORD_HEADER = 9  # opcode (1) + length (8)


@dataclass
class ChunkInfo:
    """Where one chunk's records lie in the file."""

    start_offset: int  # file offset of the chunk record's opcode
    length: int  # whole record, opcode and length included
    data_offset: int  # file offset of the (compressed) records bytes
    data_length: int
    compression: str
    uncompressed_size: int
    uncompressed_crc: int


@dataclass
class ChannelIndex:
    """Messages of one channel in log-time order: ``log_time_ns[i]`` is at ``chunk[i]``/``offset[i]``.

    ``chunk[i] == -1`` means the message is a top-level record at file offset ``offset[i]``; otherwise
    ``offset[i]`` is its offset inside the decompressed chunk ``chunk[i]``.
    """

    channel: Channel
    schema: Schema | None
    log_time_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    chunk: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.log_time_ns.shape[0])


class _Collector:
    """Accumulates (log_time, chunk, offset) triples per channel before sorting them once."""

    def __init__(self) -> None:
        self.parts: dict[int, list[np.ndarray]] = {}
        self.single: dict[int, list[tuple[int, int, int]]] = {}

    def add_block(self, channel_id: int, chunk_id: int, pairs: np.ndarray) -> None:
        # pairs: (N, 2) uint64 of (log_time, offset)
        block = np.empty((pairs.shape[0], 3), np.int64)
        block[:, 0] = pairs[:, 0].astype(np.int64)
        block[:, 1] = chunk_id
        block[:, 2] = pairs[:, 1].astype(np.int64)
        self.parts.setdefault(channel_id, []).append(block)

    def add(self, channel_id: int, chunk_id: int, log_time: int, offset: int) -> None:
        self.single.setdefault(channel_id, []).append((log_time, chunk_id, offset))

    def finish(self, channel_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        blocks = list(self.parts.get(channel_id, []))
        if self.single.get(channel_id):
            blocks.append(np.asarray(self.single[channel_id], np.int64).reshape(-1, 3))
        if not blocks:
            return np.zeros(0, np.int64), np.zeros(0, np.int32), np.zeros(0, np.int64)
        allb = np.concatenate(blocks, axis=0)
        # file order first (chunk, offset), then a stable sort on time keeps equal times in file order
        order = np.lexsort((allb[:, 2], allb[:, 1]))
        allb = allb[order]
        order = np.argsort(allb[:, 0], kind="stable")
        allb = allb[order]
        return allb[:, 0].copy(), allb[:, 1].astype(np.int32), allb[:, 2].copy()


# what a record whose fields do not parse raises (a length past its end, bytes that are not UTF-8)
_RECORD_ERRORS = (McapError, ValueError, struct.error, EOFError)


def _unreadable(opcode: int, pos: int, e: Exception) -> str:
    return f"record (opcode 0x{opcode:02x}) at offset {pos} unreadable ({type(e).__name__}: {e}); skipped"


def _read_prefixed_string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    n = int.from_bytes(buf[pos : pos + 4], "little")
    return bytes(buf[pos + 4 : pos + 4 + n]).decode("utf-8", "replace"), pos + 4 + n


# A chunk is decompressed whole, so its size is bounded, and the codec is held to the size the chunk
# declares: a zstd frame states its own content size, which zstandard trusts over max_output_size (32 KB of
# zstd can state and hold 1 GiB of zeros). Writers close a chunk at a few MB, or at one large message.
MAX_CHUNK_BYTES = 512 << 20


def _decompress(compression: str, data: bytes, uncompressed_size: int) -> bytes:
    if compression == "":
        return data
    if uncompressed_size > MAX_CHUNK_BYTES:
        raise ValueError(
            f"it declares {uncompressed_size} bytes uncompressed, more than the {MAX_CHUNK_BYTES >> 20} MiB "
            "a chunk may hold"
        )
    if compression == "zstd":
        import zstandard

        stated = zstandard.frame_content_size(data)
        if stated >= 0 and stated != uncompressed_size:
            raise ValueError(f"its zstd frame states {stated} bytes, the chunk {uncompressed_size}")
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=max(uncompressed_size, 1))
    if compression == "lz4":
        import lz4.frame

        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=uncompressed_size + 1)
        if len(out) > uncompressed_size:
            raise ValueError(f"it holds more than the {uncompressed_size} bytes it declares")
        return bytes(out)
    raise ValueError(f"unsupported chunk compression {compression!r}")


class McapIndex:
    """Open an MCAP file and index its messages per channel; see the module docstring for the cost model."""

    def __init__(self, path: str | Path, *, chunk_cache_bytes: int = 64 << 20) -> None:
        self.path = Path(path)
        self.problems: list[str] = []  # non-fatal problems found while indexing (truncation, bad chunks)
        self.indexed_by: str = ""  # "summary" or "scan"
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunks: list[ChunkInfo] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.index: dict[int, ChannelIndex] = {}
        self._chunk_cache = ByteLRU(chunk_cache_bytes)
        self._lock = threading.Lock()
        self._fd = self._open_fd()
        try:
            self.file_size = os.fstat(self._fd).st_size
            self._check_magic()
            collector = _Collector()
            if not self._index_from_summary(collector):
                self._index_by_scan(collector)
            for cid, channel in self.channels.items():
                t, c, o = collector.finish(cid)
                schema = self.schemas.get(channel.schema_id) if channel.schema_id else None
                self.index[cid] = ChannelIndex(channel, schema, t, c, o)
        except BaseException:
            self.close()
            raise

    # --- opening ----------------------------------------------------------------------------------
    def _open_fd(self) -> int:
        p = self.path
        if not p.exists():
            raise RecordingError(p, "no such file")
        if p.is_dir():
            mcaps = sorted(p.glob("*.mcap"))
            if (p / "metadata.yaml").exists() and len(mcaps) == 1:
                self.path = p = mcaps[
                    0
                ]  # a ROS 2 bag folder with MCAP storage: its one file is the recording
            else:
                hint = ""
                if (p / "metadata.yaml").exists():
                    hint = (
                        f" (a ROS 2 bag folder with {len(mcaps)} .mcap files: open one of them)"
                        if mcaps
                        else " (a ROS 2 bag folder: run `handover-studio convert` first)"
                    )
                raise RecordingError(p, f"is a directory, not an MCAP file{hint}")
        try:
            return os.open(p, os.O_RDONLY)
        except PermissionError:
            raise RecordingError(p, "permission denied (file is not readable)") from None
        except OSError as e:
            raise RecordingError(p, f"cannot open: {e.strerror or e}") from None

    def _pread(self, n: int, offset: int) -> bytes:
        """Up to ``n`` bytes at ``offset``; never more than the file holds there (a corrupt length field can
        ask for 2**64 bytes, which ``os.pread`` would try to allocate)."""
        if self._fd < 0:
            raise RecordingError(self.path, "recording is closed")
        size = getattr(self, "file_size", None)
        if size is not None:
            if offset < 0 or offset >= size:
                return b""
            n = max(0, min(n, size - offset))
        try:
            return os.pread(self._fd, n, offset)
        except OSError as e:
            raise RecordingError(self.path, f"read error at offset {offset}: {e.strerror or e}") from None

    def _check_magic(self) -> None:
        head = self._pread(len(MAGIC), 0)
        if len(head) == 0:
            raise RecordingError(self.path, "file is empty, not an MCAP file")
        if head != MAGIC:
            kind = ""
            if head.startswith(b"#ROSBAG"):
                kind = " (a ROS 1 bag: run `handover-studio convert` first)"
            elif head.startswith(b"SQLite"):
                kind = " (a ROS 2 sqlite bag: run `handover-studio convert` first)"
            raise RecordingError(self.path, f"not an MCAP file: it starts with {head[:8]!r}{kind}")
        try:
            buf = self._pread(_RECORD_HEADER + 4096, len(MAGIC))
            if buf and buf[0] == Opcode.HEADER:
                profile, pos = _read_prefixed_string(buf, _RECORD_HEADER)
                library, _ = _read_prefixed_string(buf, pos)
                self.header = Header(profile, library)
        except Exception:  # a broken header is not fatal: the records after it may be fine
            self.problems.append("header record unreadable")

    def _index_from_summary(self, collector: _Collector) -> bool:
        if (
            self.file_size < 2 * len(MAGIC) + 29
            or self._pread(len(MAGIC), self.file_size - len(MAGIC)) != MAGIC
        ):
            self.problems.append("no footer (file truncated or still being written): indexed by scanning")
            return False
        try:
            with open(self.path, "rb") as f:
                summary = SeekingReader(f).get_summary()
        except (McapError, ValueError, struct.error, EOFError, OSError) as e:
            self.problems.append(f"summary unreadable ({type(e).__name__}: {e}): indexed by scanning")
            return False
        if summary is None or not summary.chunk_indexes:
            return False  # unchunked or summary-less file: the scan handles it
        self.schemas = dict(summary.schemas)
        self.channels = dict(summary.channels)
        for mi in summary.metadata_indexes:
            try:
                raw = self._pread(mi.length, mi.offset)
                rec = Metadata.read(ReadDataStream(io.BytesIO(raw[_RECORD_HEADER:])))
                self.metadata[rec.name] = dict(rec.metadata)
            except Exception as e:
                self.problems.append(f"metadata {mi.name!r} unreadable: {e}")
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            comp_len = len(ci.compression.encode())
            info = ChunkInfo(
                start_offset=ci.chunk_start_offset,
                length=ci.chunk_length,
                data_offset=ci.chunk_start_offset + _RECORD_HEADER + 28 + 4 + comp_len + 8,
                data_length=ci.compressed_size,
                compression=ci.compression,
                uncompressed_size=ci.uncompressed_size,
                uncompressed_crc=0,
            )
            if info.start_offset + info.length > self.file_size:
                self.problems.append(f"chunk at offset {info.start_offset} runs past the end of the file")
                continue
            chunk_id = len(self.chunks)
            self.chunks.append(info)
            if ci.message_index_length > 0 and ci.message_index_offsets:
                start = ci.chunk_start_offset + ci.chunk_length
                raw = self._pread(ci.message_index_length, start)
                if self._parse_message_indexes(raw, chunk_id, collector):
                    continue
            # no (or broken) message indexes for this chunk: read the chunk itself
            self._index_chunk_records(chunk_id, collector)
        # a summary may leave schemas out (repeat_schemas=False): they are in the chunks, read them from there
        missing = {
            c.schema_id for c in self.channels.values() if c.schema_id and c.schema_id not in self.schemas
        }
        for chunk_id in range(len(self.chunks)):
            if not missing:
                break
            try:
                self._walk_chunk(self.chunk_data(chunk_id), chunk_id, None)
            except RecordingError as e:
                self.problems.append(e.problem)
            missing -= set(self.schemas)
        self.indexed_by = "summary"
        return True

    def _parse_message_indexes(self, raw: bytes, chunk_id: int, collector: _Collector) -> bool:
        pos = 0
        blocks: list[tuple[int, np.ndarray]] = []
        try:
            while pos + _RECORD_HEADER <= len(raw):
                opcode = raw[pos]
                length = _U64.unpack_from(raw, pos + 1)[0]
                body = pos + _RECORD_HEADER
                if body + length > len(raw):
                    return False
                if opcode == Opcode.MESSAGE_INDEX:
                    channel_id = int.from_bytes(raw[body : body + 2], "little")
                    n_bytes = int.from_bytes(raw[body + 2 : body + 6], "little")
                    pairs = np.frombuffer(raw, "<u8", count=n_bytes // 8, offset=body + 6).reshape(-1, 2)
                    blocks.append((channel_id, pairs))
                pos = body + length
        except (ValueError, struct.error):
            return False
        if any(cid not in self.channels for cid, _ in blocks):
            return False  # the summary does not repeat this chunk's channels: read them from the chunk
        for channel_id, pairs in blocks:
            collector.add_block(channel_id, chunk_id, pairs)
        return True

    def _index_chunk_records(self, chunk_id: int, collector: _Collector) -> None:
        try:
            data = self.chunk_data(chunk_id)
        except RecordingError as e:
            self.problems.append(e.problem)
            return
        self._walk_chunk(data, chunk_id, collector)

    def _walk_chunk(self, data: bytes, chunk_id: int, collector: _Collector | None) -> None:
        """Read a chunk's records: schemas and channels always, messages into ``collector`` if given."""
        pos = 0
        n = len(data)
        while pos + _RECORD_HEADER <= n:
            opcode = data[pos]
            length = _U64.unpack_from(data, pos + 1)[0]
            body = pos + _RECORD_HEADER
            if body + length > n:
                self.problems.append(f"chunk {chunk_id}: record at offset {pos} runs past the chunk end")
                return
            try:
                if opcode == Opcode.MESSAGE:
                    if collector is not None:
                        channel_id, _, log_time, _ = _MSG_HEADER.unpack_from(data[body : body + length])
                        collector.add(channel_id, chunk_id, log_time, pos)
                elif opcode == Opcode.SCHEMA:
                    schema = Schema.read(ReadDataStream(io.BytesIO(data[body : body + length])))
                    self.schemas.setdefault(schema.id, schema)
                elif opcode == Opcode.CHANNEL:
                    channel = Channel.read(ReadDataStream(io.BytesIO(data[body : body + length])))
                    self.channels.setdefault(channel.id, channel)
            except _RECORD_ERRORS as e:
                self.problems.append(f"chunk {chunk_id}: {_unreadable(opcode, pos, e)}")
            pos = body + length

    def _index_by_scan(self, collector: _Collector) -> None:
        """Walk the records from the start; stop at the first one that does not fit in the file."""
        self.indexed_by = "scan"
        pos = len(MAGIC)
        size = self.file_size
        while pos + _RECORD_HEADER <= size:
            head = self._pread(_RECORD_HEADER, pos)
            opcode = head[0]
            length = _U64.unpack_from(head, 1)[0]
            body = pos + _RECORD_HEADER
            if body + length > size:
                self.problems.append(
                    f"truncated: record (opcode 0x{opcode:02x}) at offset {pos} needs {length} bytes, "
                    f"file ends after {size - body}; messages after offset {pos} are lost"
                )
                break
            if opcode == Opcode.FOOTER:
                break
            try:
                self._scan_record(opcode, pos, length, collector)
            except _RECORD_ERRORS as e:
                self.problems.append(_unreadable(opcode, pos, e))
            pos = body + length

    def _scan_record(self, opcode: int, pos: int, length: int, collector: _Collector) -> None:
        body = pos + _RECORD_HEADER
        if opcode == Opcode.CHUNK:
            head2 = self._pread(28 + 4 + 256, body)
            uncompressed_size, crc = struct.unpack_from("<QI", head2, 16)
            compression, p2 = _read_prefixed_string(head2, 28)
            data_length = _U64.unpack_from(self._pread(8, body + p2), 0)[0]
            if p2 + 8 + data_length > length:
                raise ValueError(f"its records ({data_length} bytes) run past the chunk's {length} bytes")
            info = ChunkInfo(
                start_offset=pos,
                length=_RECORD_HEADER + length,
                data_offset=body + p2 + 8,
                data_length=data_length,
                compression=compression,
                uncompressed_size=uncompressed_size,
                uncompressed_crc=crc,
            )
            chunk_id = len(self.chunks)
            self.chunks.append(info)
            self._index_chunk_records(chunk_id, collector)
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.METADATA):
            stream = ReadDataStream(io.BytesIO(self._pread(length, body)))
            if opcode == Opcode.SCHEMA:
                schema = Schema.read(stream)
                self.schemas.setdefault(schema.id, schema)
            elif opcode == Opcode.CHANNEL:
                channel = Channel.read(stream)
                self.channels.setdefault(channel.id, channel)
            else:
                md = Metadata.read(stream)
                self.metadata[md.name] = dict(md.metadata)
        elif opcode == Opcode.MESSAGE:
            channel_id, _, log_time, _ = _MSG_HEADER.unpack_from(self._pread(min(length, 22), body), 0)
            collector.add(channel_id, -1, log_time, pos)
        # DATA_END: the summary after it is unusable (or we would not be scanning); keep walking to the footer

    # --- reading ----------------------------------------------------------------------------------
    def chunk_data(self, chunk_id: int) -> bytes:
        """The decompressed records of chunk ``chunk_id`` (cached, CRC-checked where the file has a CRC)."""
        cached = self._chunk_cache.get(chunk_id)
        if cached is not None:
            return cached  # type: ignore[no-any-return]
        info = self.chunks[chunk_id]
        raw = self._pread(info.data_length, info.data_offset)
        if len(raw) != info.data_length:
            raise RecordingError(self.path, f"chunk at offset {info.start_offset} is truncated")
        if info.uncompressed_crc == 0 and info.compression:
            # the summary's chunk index carries no CRC: read it from the chunk header
            info.uncompressed_crc = struct.unpack_from(
                "<I", self._pread(4, info.start_offset + _RECORD_HEADER + 24)
            )[0]
        try:
            data = _decompress(info.compression, raw, info.uncompressed_size)
        except Exception as e:
            raise RecordingError(
                self.path, f"chunk at offset {info.start_offset} is corrupt ({info.compression}: {e})"
            ) from None
        if info.uncompressed_crc and zlib.crc32(data) != info.uncompressed_crc:
            raise RecordingError(self.path, f"chunk at offset {info.start_offset} is corrupt (CRC mismatch)")
        self._chunk_cache.put(chunk_id, data, len(data))
        return data

    def message_data(self, channel_id: int, i: int) -> tuple[int, bytes]:
        """``(log_time_ns, payload bytes)`` of message ``i`` (in log-time order) of ``channel_id``."""
        ci = self.index[channel_id]
        chunk_id = int(ci.chunk[i])
        offset = int(ci.offset[i])
        if chunk_id < 0 or self.chunks[chunk_id].compression == "":
            base = offset if chunk_id < 0 else self.chunks[chunk_id].data_offset + offset
            head = self._pread(_RECORD_HEADER + 22, base)
            if len(head) < _RECORD_HEADER + 22:
                raise RecordingError(self.path, f"message {i} is truncated", topic=ci.channel.topic)
            length = _U64.unpack_from(head, 1)[0]
            if length < 22:
                raise RecordingError(
                    self.path, f"message {i} is corrupt (record of {length} bytes)", topic=ci.channel.topic
                )
            _, _, log_time, _ = _MSG_HEADER.unpack_from(head, _RECORD_HEADER)
            payload = self._pread(length - 22, base + _RECORD_HEADER + 22)
            if len(payload) != length - 22:
                raise RecordingError(self.path, "message is truncated", topic=ci.channel.topic)
            return int(log_time), payload
        data = self.chunk_data(chunk_id)
        # the message index is read from the file too: its offset and the record's length stay in the chunk
        if offset < 0 or offset + _RECORD_HEADER + 22 > len(data):
            raise RecordingError(
                self.path,
                f"message {i}: its index points at offset {offset}, past the chunk's {len(data)} bytes",
                topic=ci.channel.topic,
            )
        length = _U64.unpack_from(data, offset + 1)[0]
        if length < 22 or offset + _RECORD_HEADER + length > len(data):
            raise RecordingError(
                self.path,
                f"message {i} at chunk offset {offset} is corrupt (record of {length} bytes, chunk of {len(data)})",
                topic=ci.channel.topic,
            )
        _, _, log_time, _ = _MSG_HEADER.unpack_from(data, offset + _RECORD_HEADER)
        start = offset + _RECORD_HEADER + 22
        return int(log_time), data[start : offset + _RECORD_HEADER + length]

    def close(self) -> None:
        fd, self._fd = getattr(self, "_fd", -1), -1
        if fd >= 0:
            os.close(fd)
        self._chunk_cache.clear()
