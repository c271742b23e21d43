"""A least-recently-used cache bounded by the bytes its values hold, not by their number.

One class for the three caches of the app: the recording reader's decoded frames and MCAP chunks
(:mod:`app.recording.reader`, :mod:`app.recording.index`), the dashboard's shared recordings' decoded
frames (:mod:`app.server.library`) and its per-frame pipeline results (:mod:`app.server.cache`).
"""

from __future__ import annotations

import sys
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import fields, is_dataclass
from typing import Any

import numpy as np


def approx_nbytes(value: Any, _depth: int = 0) -> int:
    """A cheap estimate of the memory ``value`` holds: exact for arrays and bytes, rough for the rest."""
    if isinstance(value, np.ndarray):
        return int(value.nbytes) + 112
    if isinstance(value, bytes | bytearray | memoryview):
        return len(value) + 33
    if _depth > 3:
        return 64
    if isinstance(value, dict):
        return 64 + sum(approx_nbytes(k, _depth + 1) + approx_nbytes(v, _depth + 1) for k, v in value.items())
    if isinstance(value, list | tuple):
        return 56 + sum(approx_nbytes(v, _depth + 1) for v in value)
    if is_dataclass(value) and not isinstance(value, type):
        return 64 + sum(approx_nbytes(getattr(value, f.name), _depth + 1) for f in fields(value))
    return int(sys.getsizeof(value))


class ByteLRU:
    """``get``/``put`` with eviction of the least recently used entries once ``max_bytes`` is exceeded.

    ``put`` takes the value's size in bytes, or estimates it with ``sizer`` (default
    :func:`approx_nbytes`). ``max_entries`` also bounds the number of entries. The newest
    ``min_entries`` entries are never evicted: with 0 (the default) a value larger than ``max_bytes``
    is not kept at all; with 1 the last value put is kept whatever its size (the dashboard's frame
    cache: the tab and the workers want the frame just decoded). Thread-safe: the dashboard reads
    from a pool of threads.
    """

    def __init__(
        self,
        max_bytes: int,
        *,
        max_entries: int | None = None,
        min_entries: int = 0,
        sizer: Callable[[Any], int] = approx_nbytes,
    ) -> None:
        self.max_bytes = int(max_bytes)
        self.max_entries = max_entries
        self.min_entries = int(min_entries)
        self.sizer = sizer
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self.evictions = 0
        self._data: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        with self._lock:
            return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._data

    def get(self, key: Hashable) -> Any | None:
        with self._lock:
            item = self._data.get(key)
            if item is None:
                self.misses += 1
                return None
            self._data.move_to_end(key)
            self.hits += 1
            return item[0]

    def put(self, key: Hashable, value: Any, nbytes: int | None = None) -> None:
        size = self.sizer(value) if nbytes is None else int(nbytes)
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self.nbytes -= old[1]
            if size > self.max_bytes and self.min_entries == 0:
                return
            self._data[key] = (value, size)
            self.nbytes += size
            while len(self._data) > self.min_entries and (
                self.nbytes > self.max_bytes
                or (self.max_entries is not None and len(self._data) > self.max_entries)
            ):
                _, (_, evicted) = self._data.popitem(last=False)
                self.nbytes -= evicted
                self.evictions += 1

    def discard(self, key: Hashable) -> None:
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self.nbytes -= old[1]

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self.nbytes = 0
