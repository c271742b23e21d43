"""``bench-dashboard``: the dashboard measured with a real headless Chromium as the client.

The server runs in its own process (``handover-studio serve``) on a folder holding the recordings
benchmark's 1 GB, 640x480 recording (built with :func:`app.recording.bench.generate` when missing).
Chromium loads the page; every websocket message it receives is decoded (Playwright hands us the
bytes the page got), so we know when each frame reached the browser and which frame it was.

Measured:
- playback rate in the browser with overlays and pipelines off: distinct frames received per second
  while playing at 1x for ``--play-s`` seconds (the recording is 30 fps, so 30 is the ceiling);
- seek latency: typing a random frame number into "Jump to frame" until the image of that frame
  arrives in the browser (Playwright's own round trip included, so an upper bound);
- the server process's peak resident memory (VmHWM) over the whole run.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from app.server.browser import chromium_page, decode_window

DEFAULT_RECORDING = Path("/tmp/handover-studio-bench/bench_1gb.mcap")


def _peak_rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


class FrameLog:
    """Frames the page received: (receive time, frame index) for each websocket message carrying an image."""

    def __init__(self) -> None:
        self.frames: list[tuple[float, int]] = []
        self.bytes = 0
        self._lock = threading.Lock()
        self._last_index = -1
        self.sent: list[tuple[float, float]] = []

    def on_frame(self, payload: Any) -> None:
        now = time.perf_counter()
        if not isinstance(payload, bytes | bytearray):
            return
        try:
            messages = decode_window(bytes(payload))
        except Exception:
            return
        has_image = False
        index = None
        for m in messages:
            t = m.get("type")
            if (
                (t == "SceneNodeUpdateMessage" and "_data" in m.get("updates", {}))
                or t == "ImageMessage"
                or (t == "BackgroundImageMessage" and m.get("rgb_data"))
            ):
                has_image = True
            if t == "GuiUpdateMessage":
                content = m.get("updates", {}).get("_markdown") or m.get("updates", {}).get("content")
                if isinstance(content, str) and content.startswith("**Frame "):
                    with contextlib.suppress(ValueError):
                        index = int(content.split("**Frame ", 1)[1].split(" ", 1)[0])
        with self._lock:
            self.bytes += len(payload)
            if index is not None:
                self._last_index = index
            if has_image:
                self.frames.append((now, self._last_index if index is None else index))

    def on_sent(self, payload: Any) -> None:
        """Messages the page sent: keep (time, value) of GUI updates (the seek requests)."""
        now = time.perf_counter()
        if not isinstance(payload, bytes | bytearray):
            return
        try:
            import msgspec

            m = msgspec.msgpack.decode(bytes(payload))
        except Exception:
            return
        if isinstance(m, dict) and m.get("type") == "GuiUpdateMessage":
            value = m.get("updates", {}).get("value")
            if isinstance(value, int | float) and not isinstance(value, bool):
                with self._lock:
                    self.sent.append((now, value))

    def snapshot(self) -> list[tuple[float, int]]:
        with self._lock:
            return list(self.frames)


def _start_server(
    folder: Path, name: str, port: int, overlays: bool = False
) -> tuple[subprocess.Popen[str], str]:
    cmd = [
        sys.executable,
        "-m",
        "app.cli",
        "serve",
        "--recordings",
        str(folder),
        "--port",
        str(port),
        "--open",
        name,
        "--overlays",
        "on" if overlays else "off",
    ]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=Path(__file__).parents[2],
    )
    assert proc.stdout is not None
    deadline = time.monotonic() + 120
    url = ""
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            if proc.poll() is not None:
                raise RuntimeError(f"the dashboard exited with {proc.returncode}")
            continue
        if line.startswith("Handover Studio dashboard: "):
            url = line.split(": ", 1)[1].split()[0]
            break
    if not url:
        proc.kill()
        raise RuntimeError("the dashboard did not print its URL within 120 s")
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()  # type: ignore[union-attr]
    return proc, url


def measure(proc: subprocess.Popen[str], url: str, *, play_s: float, seeks: int, seed: int) -> dict[str, Any]:
    """Drive one running dashboard (ours or the peer) in Chromium; stops the server at the end."""
    out: dict[str, Any] = {}
    try:
        log = FrameLog()
        with chromium_page(1280, 800) as (_browser, page):

            def _watch(ws: Any) -> None:
                ws.on("framereceived", log.on_frame)
                ws.on("framesent", log.on_sent)

            page.on("websocket", _watch)
            t_load = time.perf_counter()
            page.goto(url + "/")
            page.get_by_text("Frame 0 /").first.wait_for(timeout=60_000)
            out["first_frame_s"] = time.perf_counter() - t_load
            page.wait_for_timeout(1000)
            out["server_rss_mb_idle"] = _rss_mb(proc.pid)

            # ---- playback rate ----
            page.get_by_role("button", name="Play").click()
            page.wait_for_timeout(1500)  # warm up
            t0 = time.perf_counter()
            page.wait_for_timeout(int(play_s * 1000))
            t1 = time.perf_counter()
            page.get_by_role("button", name="Pause").click()
            window = [(t, i) for t, i in log.snapshot() if t0 <= t <= t1]
            distinct = len({i for _, i in window})
            out["play_fps"] = distinct / (t1 - t0)
            out["play_images_per_s"] = len(window) / (t1 - t0)
            gaps = sorted(b[0] - a[0] for a, b in zip(window[:-1], window[1:], strict=True))
            out["play_gap_ms_p95"] = 1e3 * gaps[int(0.95 * (len(gaps) - 1))] if gaps else float("nan")
            out["play_mbit_s"] = 8 * log.bytes / 1e6 / max(t1 - t_load, 1e-9)

            # ---- seeks ----
            page.wait_for_timeout(500)
            page.get_by_text("Speed · jump · loop").click()
            field = page.get_by_label("Jump to frame")
            field.wait_for(timeout=10_000)
            n_frames = int(page.get_by_text("Frame ").first.inner_text().split("/")[1].split()[0]) + 1
            rng = random.Random(seed)
            latencies = []
            wire = []  # from the page sending the request to the page receiving the frame
            for _ in range(seeks):
                target = rng.randrange(1, n_frames - 1)
                n_before = len(log.snapshot())
                t_seek = time.perf_counter()
                field.fill(str(target))
                deadline = t_seek + 10.0
                got = None
                while time.perf_counter() < deadline and got is None:
                    for t, i in log.snapshot()[n_before:]:
                        if i == target:
                            got = t
                            break
                    else:
                        page.wait_for_timeout(2)
                latencies.append((got - t_seek) * 1e3 if got is not None else float("inf"))
                with log._lock:
                    sent = [t for t, v in log.sent if t >= t_seek and int(v) == target]
                if got is not None and sent:
                    wire.append((got - sent[0]) * 1e3)
                page.wait_for_timeout(150)
            lat = sorted(latencies)
            out["seek_ms_median"] = lat[len(lat) // 2]
            out["seek_ms_p95"] = lat[int(0.95 * (len(lat) - 1))]
            out["seek_ms_max"] = lat[-1]
            out["seeks"] = len(lat)
            w = sorted(wire)
            if w:
                out["seek_request_to_frame_ms_median"] = w[len(w) // 2]
                out["seek_request_to_frame_ms_p95"] = w[int(0.95 * (len(w) - 1))]
            png = page.screenshot()
            shot = Path("/tmp/handover-studio-bench/bench_dashboard.png")
            shot.write_bytes(png)
            out["screenshot"] = str(shot)
        out["server_peak_rss_mb"] = _peak_rss_mb(proc.pid)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return out


def _start_peer(recording: Path, port: int) -> tuple[subprocess.Popen[str], str]:
    cmd = [sys.executable, "-m", "app.server.bench", "--peer", str(recording), str(port)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
        cwd=Path(__file__).parents[2],
    )
    assert proc.stdout is not None
    for line in proc.stdout:
        if line.startswith("Handover Studio dashboard: "):
            threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()  # type: ignore[union-attr]
            return proc, line.split(": ", 1)[1].split()[0]
    raise RuntimeError(f"the peer server exited with {proc.wait()}")


def serve_peer(recording: Path, port: int) -> None:
    """The peer: the plain way to replay a recording with viser (as in viser's examples). Per tab, a thread
    decodes each frame, sets it as the background image (viser re-encodes it) and sleeps 1/30 s; a
    "Jump to frame" number seeks. No clock, no frame dropping, no passthrough, no caches beyond the reader's."""
    import viser

    from app.recording import Recording

    rec = Recording.open(recording, cache_bytes=128 << 20)
    n = len(rec)
    lock = threading.Lock()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        state = {"i": 0, "playing": False, "dirty": True}
        md = client.gui.add_markdown(f"**Frame 0 / {n - 1}**")
        play = client.gui.add_button("Play")
        pause = client.gui.add_button("Pause")
        with client.gui.add_folder("Speed · jump · loop", expand_by_default=False):
            jump = client.gui.add_number("Jump to frame", initial_value=0, min=0, max=n - 1, step=1)
        play.on_click(lambda _e: state.update(playing=True))
        pause.on_click(lambda _e: state.update(playing=False))
        jump.on_update(lambda _e: state.update(i=int(jump.value), dirty=True))

        def loop() -> None:
            while client.client_id in server.get_clients():
                if state["playing"] or state["dirty"]:
                    i = int(state["i"])
                    with lock:
                        frame = rec.frame(i)
                    with client.atomic():
                        client.scene.set_background_image(frame.color, format="jpeg", jpeg_quality=80)
                        md.content = f"**Frame {i} / {n - 1}**"
                    state["dirty"] = False
                    if state["playing"]:
                        state["i"] = (i + 1) % n
                time.sleep(1 / 30)

        threading.Thread(target=loop, daemon=True).start()

    print(f"Handover Studio dashboard: http://localhost:{server.get_port()}  (peer)", flush=True)
    while True:
        time.sleep(1.0)


def run(
    recording: Path = DEFAULT_RECORDING,
    *,
    play_s: float = 10.0,
    seeks: int = 20,
    seed: int = 0,
    port: int = 8765,
    size_gb: float = 1.0,
    peer: bool = True,
    overlays: bool = False,
) -> dict[str, Any]:
    """Run the benchmark on our dashboard and (``peer``) on a plain viser replay loop; returns the figures."""
    recording = Path(recording)
    if not recording.is_file():
        from app.recording.bench import generate

        recording.parent.mkdir(parents=True, exist_ok=True)
        print(f"generating the {size_gb:g} GB benchmark recording {recording} ...", flush=True)
        generate(recording, size_gb, seed=seed)
    out: dict[str, Any] = {"recording": str(recording), "size_gb": recording.stat().st_size / (1 << 30)}
    proc, url = _start_server(recording.parent, recording.name, port, overlays)
    out["overlays"] = overlays
    out.update(measure(proc, url, play_s=play_s, seeks=seeks, seed=seed))
    if peer:
        proc, url = _start_peer(recording, port + 1)
        out["peer"] = measure(proc, url, play_s=play_s, seeks=seeks, seed=seed)
    out["pass_fps_30"] = out.get("play_fps", 0) >= 30.0 * 0.97  # the recording is 30 fps
    out["pass_seek_100ms"] = out.get("seek_request_to_frame_ms_p95", 1e9) <= 100.0
    out["pass_memory_1gb"] = out.get("server_peak_rss_mb", 1e9) <= 1024.0
    return out


def report(r: dict[str, Any]) -> str:
    lines = _report_lines(r)
    p = r.get("peer")
    if p:
        lines += [
            "",
            "peer (a plain viser replay loop: decode, set_background_image, sleep 1/30 s), same browser and file:",
            f"playback {p['play_fps']:.1f} frames/s (ours {r['play_fps']:.1f}, ratio {r['play_fps'] / max(p['play_fps'], 1e-9):.2f}x)",
            f"seek request -> frame median {p.get('seek_request_to_frame_ms_median', float('nan')):.0f} ms, p95 "
            f"{p.get('seek_request_to_frame_ms_p95', float('nan')):.0f} ms "
            f"(ours {r.get('seek_request_to_frame_ms_median', float('nan')):.0f} / {r.get('seek_request_to_frame_ms_p95', float('nan')):.0f} ms)",
            f"server peak RSS {p['server_peak_rss_mb']:.0f} MB (ours {r['server_peak_rss_mb']:.0f} MB)",
        ]
    lines.append(json.dumps({k: v for k, v in r.items() if k.startswith("pass_")}))
    return "\n".join(lines)


def _report_lines(r: dict[str, Any]) -> list[str]:
    return [
        f"recording: {r['recording']} ({r['size_gb']:.2f} GB, 640x480 JPEG at 30 fps)",
        f"first frame in the browser after page load: {r.get('first_frame_s', float('nan')):.2f} s",
        f"playback, overlays {'on' if r.get('overlays') else 'off'}, pipelines off: {r['play_fps']:.1f} distinct frames/s in the browser "
        f"({r['play_images_per_s']:.1f} images/s, p95 gap {r['play_gap_ms_p95']:.0f} ms)   target >= 30",
        f"seek to a random frame (typed frame number -> image in the browser), {r['seeks']} seeks: "
        f"median {r['seek_ms_median']:.0f} ms, p95 {r['seek_ms_p95']:.0f} ms, max {r['seek_ms_max']:.0f} ms "
        "(includes Playwright typing into the field)",
        f"seek, from the page sending the request to the page receiving that frame: median "
        f"{r.get('seek_request_to_frame_ms_median', float('nan')):.0f} ms, "
        f"p95 {r.get('seek_request_to_frame_ms_p95', float('nan')):.0f} ms   target <= 100",
        f"server peak RSS: {r['server_peak_rss_mb']:.0f} MB (idle after load {r['server_rss_mb_idle']:.0f} MB)   target <= 1024",
    ]


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--peer":
        serve_peer(Path(sys.argv[2]), int(sys.argv[3]))
