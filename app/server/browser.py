"""A real headless Chromium for the browser tests and ``bench-dashboard`` (Debian's chromium,
driven by Playwright; see ../shared/docs/FACTS.md). ``playwright install`` cannot download browsers
here, so this uses ``/usr/bin/chromium`` and installs it with apt when it is missing."""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import msgspec
import zstandard

CHROMIUM = os.environ.get("HANDOVER_STUDIO_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    # A tab in the background must keep rendering at full rate (benchmarks, screenshots).
    "--disable-background-timer-throttling",
    "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]


class BrowserUnavailable(RuntimeError):
    """Chromium or Playwright cannot be had on this machine."""


def ensure_chromium() -> str:
    """Path of a Chromium binary; installs Debian's ``chromium`` with apt when missing (root only)."""
    if os.path.exists(CHROMIUM):
        return CHROMIUM
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    if found:
        return found
    if shutil.which("apt-get") and os.geteuid() == 0:
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        subprocess.run(["apt-get", "update", "-qq"], check=False, env=env, capture_output=True)
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "chromium"], check=False, env=env, capture_output=True
        )
    found = CHROMIUM if os.path.exists(CHROMIUM) else shutil.which("chromium")
    if not found:
        raise BrowserUnavailable("chromium not found and `apt-get install -y chromium` did not provide it")
    return found


@contextmanager
def chromium_page(width: int = 1400, height: int = 860) -> Iterator[tuple[Any, Any]]:
    """``(browser, page)`` of a headless Chromium with a ``width`` x ``height`` viewport."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        raise BrowserUnavailable("playwright is not installed (pip install playwright)") from e
    exe = ensure_chromium()
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=exe, headless=True, args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport={"width": width, "height": height}, device_scale_factor=1)
            page = context.new_page()
            yield browser, page
        finally:
            browser.close()


def canvas_stats(png_bytes: bytes) -> dict[str, float]:
    """Mean, standard deviation and number of distinct colours of a screenshot (blank-canvas check)."""
    import cv2
    import numpy as np

    img = cv2.imdecode(np.frombuffer(png_bytes, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return {"mean": 0.0, "std": 0.0, "colors": 0.0}
    small = img[::4, ::4].reshape(-1, 3)
    colors = len(np.unique(small // 8, axis=0))
    return {"mean": float(img.mean()), "std": float(img.std()), "colors": float(colors)}


def decode_window(payload: bytes) -> list[dict[str, Any]]:
    """One websocket message from a viser server -> its list of message dicts (binary buffers inlined)."""
    n_inner = int.from_bytes(payload[0:8], "little")
    n_comp = int.from_bytes(payload[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(payload[16 : 16 + n_comp], max_output_size=n_inner)
    data = msgspec.msgpack.decode(inner)
    buffers: list[memoryview] = []
    offset = 16 + n_comp
    view = memoryview(payload)
    for length in data.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8
        buffers.append(view[offset : offset + length])
        offset += length

    def fix(v: Any) -> Any:
        if isinstance(v, dict):
            if "__binary_index" in v and "dtype" in v:
                return bytes(buffers[v["__binary_index"]])
            return {k: fix(x) for k, x in v.items()}
        if isinstance(v, list):
            return [fix(x) for x in v]
        return v

    return [fix(m) for m in data["messages"]]
