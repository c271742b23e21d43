"""The browser tests' Chromium (Debian's ``/usr/bin/chromium`` driven by Playwright, installed with apt
when missing); the launcher lives in :mod:`app.server.browser` because ``bench-dashboard`` uses it too."""

from __future__ import annotations

from app.server.browser import (
    CHROMIUM,
    CHROMIUM_ARGS,
    BrowserUnavailable,
    canvas_stats,
    chromium_page,
    ensure_chromium,
)

__all__ = [
    "CHROMIUM",
    "CHROMIUM_ARGS",
    "BrowserUnavailable",
    "canvas_stats",
    "chromium_page",
    "ensure_chromium",
]
