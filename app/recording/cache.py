"""A least-recently-used cache bounded by the bytes its values hold, not by their number."""

from __future__ import annotations

import sys
import threading
from collections import OrderedDict
from collections.abc import Hashable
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

    A value larger than ``max_bytes`` is not kept at all. Thread-safe (the dashboard reads from a pool).
    """

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self._data: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._data)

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
        size = approx_nbytes(value) if nbytes is None else int(nbytes)
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self.nbytes -= old[1]
            if size > self.max_bytes:
                return
            self._data[key] = (value, size)
            self.nbytes += size
            while self.nbytes > self.max_bytes and self._data:
                _, (_, evicted) = self._data.popitem(last=False)
                self.nbytes -= evicted

    def clear(self) -> None:
        with self._lock:
            self._data.clear()
            self.nbytes = 0
