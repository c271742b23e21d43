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
    "main_canvas",
]


def main_canvas(page):
    """The 3D viewport's canvas (the largest one on the page)."""
    canvases = page.locator("canvas")
    best, area = canvases.first, -1.0
    for i in range(canvases.count()):
        box = canvases.nth(i).bounding_box()
        if box and box["width"] * box["height"] > area:
            best, area = canvases.nth(i), box["width"] * box["height"]
    return best
