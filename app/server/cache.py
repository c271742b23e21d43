"""The shared, bounded cache of per-frame pipeline results."""

from __future__ import annotations

from app.lru import ByteLRU


class ResultCache(ByteLRU):
    """Thread-safe LRU of per-frame pipeline results, bounded by an estimate of their bytes.

    Keys are ``(recording_key, pipeline_key, frame_index)``; every tab reads the same cache, so a
    frame computed for one tab shows at once in another, and scrubbing back shows results without
    recomputing them. At most ``max_entries`` results are kept, however small.
    """

    def __init__(self, max_bytes: int, max_entries: int = 20_000) -> None:
        super().__init__(max_bytes, max_entries=max_entries)
