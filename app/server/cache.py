"""The shared, bounded cache of per-frame pipeline results."""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np


def estimate_nbytes(obj: Any, _depth: int = 0) -> int:
    """A rough size of a pipeline result: its arrays' bytes plus a small constant per object."""
    if _depth > 4 or obj is None:
        return 16
    if isinstance(obj, np.ndarray):
        return int(obj.nbytes) + 96
    if isinstance(obj, bytes | bytearray | str):
        return len(obj) + 48
    if isinstance(obj, dict):
        return 64 + sum(estimate_nbytes(v, _depth + 1) for v in obj.values())
    if isinstance(obj, list | tuple):
        return 56 + sum(estimate_nbytes(v, _depth + 1) for v in obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return 64 + sum(estimate_nbytes(getattr(obj, f.name), _depth + 1) for f in dataclasses.fields(obj))
    return 32


class ResultCache:
    """Thread-safe LRU of per-frame pipeline results, bounded by an estimate of their bytes.

    Keys are ``(recording_key, pipeline_key, frame_index)``; every tab reads the same cache, so a
    frame computed for one tab shows at once in another, and scrubbing back shows results without
    recomputing them.
    """

    def __init__(self, max_bytes: int, max_entries: int = 20_000) -> None:
        self.max_bytes = int(max_bytes)
        self.max_entries = int(max_entries)
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0
        self.evictions = 0

    def get(self, key: Hashable) -> Any | None:
        with self._lock:
            item = self._items.get(key)
            if item is None:
                self.misses += 1
                return None
            self._items.move_to_end(key)
            self.hits += 1
            return item[0]

    def __contains__(self, key: Hashable) -> bool:
        with self._lock:
            return key in self._items

    def put(self, key: Hashable, value: Any, nbytes: int | None = None) -> None:
        size = estimate_nbytes(value) if nbytes is None else int(nbytes)
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]
            self._items[key] = (value, size)
            self._bytes += size
            while self._items and (self._bytes > self.max_bytes or len(self._items) > self.max_entries):
                _, (_, s) = self._items.popitem(last=False)
                self._bytes -= s
                self.evictions += 1

    def discard(self, key: Hashable) -> None:
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= old[1]

    def discard_where(self, predicate: Callable[[Hashable], bool]) -> int:
        with self._lock:
            keys = [k for k in self._items if predicate(k)]
            for k in keys:
                self._bytes -= self._items.pop(k)[1]
            return len(keys)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return self._bytes

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
