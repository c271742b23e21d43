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
import math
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
from app.server.playback import SPEED_MAX

DEFAULT_RECORDING = Path("/tmp/handover-studio-bench/bench_1gb.mcap")


def peak_rss_mb(pid: int) -> float:
    """A running process's peak resident memory (``VmHWM``) in MB; NaN when it has ended."""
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
        # pipeline status lines ("✓ frame N · ..."): (receive time, the markdown's id, N)
        self.results: list[tuple[float, str, int]] = []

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
                if isinstance(content, str) and content.startswith("✓ frame "):
                    with contextlib.suppress(ValueError):
                        n = int(content.split("✓ frame ", 1)[1].split(" ", 1)[0])
                        with self._lock:
                            self.results.append((now, str(m.get("uuid", "")), n))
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
    folder: Path, name: str, port: int, overlays: bool = False, models_dir: Path | None = None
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
        *(["--models-dir", str(models_dir)] if models_dir is not None else []),
    ]
    return _start(cmd, "the dashboard")


def _stop_server(proc: subprocess.Popen[str]) -> None:
    """Ctrl-C to a server started by :func:`_start`; killed when it has not ended within 10 s."""
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        proc.kill()


def _start(cmd: list[str], what: str) -> tuple[subprocess.Popen[str], str]:
    """Start a server (ours or the peer) and wait for the URL it prints; its output is drained after."""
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
                raise RuntimeError(f"{what} exited with {proc.returncode}")
            continue
        if line.startswith("Handover Studio dashboard: "):
            url = line.split(": ", 1)[1].split()[0]
            break
    if not url:
        proc.kill()
        raise RuntimeError(f"{what} did not print its URL within 120 s")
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
        out["server_peak_rss_mb"] = peak_rss_mb(proc.pid)
    finally:
        _stop_server(proc)
    return out


def _start_peer(recording: Path, port: int) -> tuple[subprocess.Popen[str], str]:
    return _start(
        [sys.executable, "-m", "app.server.bench", "--peer", str(recording), str(port)], "the peer server"
    )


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


# ---------------------------------------------------------------------------------- pipelines on
PIPELINES_RECORDING = Path("/tmp/handover-studio-bench/sample_handover_75.mcap")
SHARED_MODELS = Path(__file__).resolve().parents[2].parent / "shared" / "models"


def offline_pipelines(recording: Path, models_dir: Path | None, seconds: float) -> dict[str, Any]:
    """Both pipelines with their default parameters, built as the dashboard's workers build them, each in
    its own thread on the recording's frames in order (as the dashboard runs one worker per pipeline) for
    ``seconds`` after its first result; the pose pipeline takes the tracker's box of each frame, as the
    dashboard gives it with both on (the tracker goes on feeding boxes until the pose pipeline is done).
    Results a second, per pipeline and for both (the slower one)."""
    from app.recording import Recording
    from app.server.workers import PIPELINES, box_of

    out: dict[str, Any] = {}
    errors: list[BaseException] = []
    boxes: dict[int, Any] = {}  # frame -> the tracker's box there
    cond = threading.Condition()
    done = {"pose": False, "tracker": False}

    def box_at(i: int) -> Any:
        with cond:
            while i not in boxes and not done["tracker"]:
                cond.wait(0.1)
            return boxes.get(i)

    def run(name: str) -> None:
        try:
            t_make = time.perf_counter()
            runner = PIPELINES[name].create({}, models_dir)
            with Recording.open(recording) as rec:
                times: list[float] = []
                for i in range(len(rec)):
                    if errors or (name == "tracker" and done["pose"]):
                        break
                    frame = rec.frame(i)
                    if name == "pose":
                        runner.step(frame, object_box=box_at(i))
                    else:
                        result = runner.step(frame)
                        with cond:
                            boxes[i] = box_of(result)
                            cond.notify_all()
                    if not times or times[-1] - times[0] < seconds:
                        times.append(time.perf_counter())
                    elif name == "pose":
                        break
            n = len(times) - 1  # results after the first (which carries the model loading)
            out[name] = {
                "first_result_s": times[0] - t_make if times else float("nan"),
                "results": n,
                "results_per_s": n / (times[-1] - times[0]) if n > 0 else float("nan"),
            }
        except BaseException as e:  # reported by the caller
            errors.append(e)
        finally:
            with cond:
                done[name] = True
                cond.notify_all()

    threads = [threading.Thread(target=run, args=(name,), daemon=True) for name in ("pose", "tracker")]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    out["both_per_s"] = min(out["pose"]["results_per_s"], out["tracker"]["results_per_s"])
    return out


def measure_pipelines(
    proc: subprocess.Popen[str], url: str, *, play_s: float, speed: float = 1.0
) -> dict[str, Any]:
    """Tick both pipelines' "Run" boxes in Chromium, wait for both first results, play at ``speed`` for
    ``play_s`` seconds and count the fresh frames the page receives (while pipelines run, a tab shows
    the newest frame whose results are all ready) and each pipeline's fresh status lines."""
    out: dict[str, Any] = {}
    try:
        log = FrameLog()
        with chromium_page(1280, 800) as (_browser, page):
            page.on("websocket", lambda ws: ws.on("framereceived", log.on_frame))
            page.goto(url + "/")
            page.get_by_text("Frame 0 /").first.wait_for(timeout=60_000)
            page.get_by_role("tab", name="Pipelines").click()
            runs = page.get_by_label("Run", exact=True)
            runs.nth(1).wait_for(timeout=120_000)
            deadline = time.monotonic() + 180
            while not (runs.nth(0).is_enabled() and runs.nth(1).is_enabled()):
                if time.monotonic() > deadline:
                    raise RuntimeError("the pipelines' Run boxes stayed disabled (runners not importable?)")
                page.wait_for_timeout(200)
            t_tick = time.perf_counter()
            runs.nth(0).check()
            runs.nth(1).check()
            page.wait_for_function(
                "() => (document.body.innerText.match(/✓ frame 0\\b/g) || []).length >= 2", timeout=180_000
            )
            out["both_first_results_s"] = time.perf_counter() - t_tick
            page.wait_for_timeout(500)
            if speed != 1.0:
                page.get_by_text("Speed · jump · loop").click()
                # the slider's number box: its row is the one whose label is "Speed ×"
                row = page.get_by_text("Speed ×", exact=True).locator(
                    "xpath=ancestor::div[contains(@class, 'mantine-Flex-root')][1]"
                )
                field = row.locator("input[inputmode=decimal]").first
                field.wait_for(timeout=10_000)
                field.fill(f"{speed:g}")
                field.press("Enter")
                page.wait_for_timeout(300)
            seen_before = {i for _, i in log.snapshot()}
            page.get_by_role("button", name="Play").click()
            page.wait_for_timeout(1500)  # the first frames after the start carry the workers' warm-up
            t0 = time.perf_counter()
            page.wait_for_timeout(int(play_s * 1000))
            t1 = time.perf_counter()
            page.get_by_role("button", name="Pause").click()
            window = [(t, i) for t, i in log.snapshot() if t0 <= t <= t1]
            fresh = {i for _, i in window} - seen_before
            out["page_fresh_frames"] = len(fresh)
            out["page_fresh_per_s"] = len(fresh) / (t1 - t0)
            with log._lock:
                res = [(t, u, n) for t, u, n in log.results if t0 <= t <= t1]
            per: dict[str, set[int]] = {}
            for _, u, n in res:
                per.setdefault(u, set()).add(n)
            out["page_status_fresh_per_s"] = sorted(len(v - seen_before) / (t1 - t0) for v in per.values())
            out["play_s"] = t1 - t0
            shot = Path("/tmp/handover-studio-bench/bench_dashboard_pipelines.png")
            shot.write_bytes(page.screenshot())
            out["screenshot"] = str(shot)
        out["server_peak_rss_mb"] = peak_rss_mb(proc.pid)
    finally:
        _stop_server(proc)
    return out


def recording_rate(recording: Path) -> float:
    """The recording's frames a second (frames over its span)."""
    from app.recording import Recording

    with Recording.open(recording) as rec:
        n = len(rec)
        t0, t1 = rec.frame(0).t_ns, rec.frame(n - 1).t_ns
    return (n - 1) / max((t1 - t0) * 1e-9, 1e-9) if n > 1 else 10.0


def run_pipelines(
    recording: Path | None = None, *, play_s: float = 20.0, port: int = 8765, models_dir: Path | None = None
) -> dict[str, Any]:
    """The live loop with both pipelines on against the same pipelines offline, in the same run: first
    offline (no server running), then the dashboard in Chromium. The recording defaults to ``make run``'s
    sample made longer (75 frames a variation, 30 s at 10 Hz, so playback never wraps onto cached results)."""
    models = models_dir or (SHARED_MODELS if SHARED_MODELS.is_dir() else None)
    if recording is None:
        recording = PIPELINES_RECORDING
        if not recording.is_file():
            from app.generate.sample import generate_sample

            print(f"generating {recording} ...", flush=True)
            generate_sample(recording, frames_per_variation=75)
    recording = Path(recording)
    out: dict[str, Any] = {"recording": str(recording), "models_dir": str(models) if models else None}
    out["offline"] = offline_pipelines(recording, models, play_s)
    # the page cannot show more fresh frames than the replay offers: play fast enough that the recording
    # offers at least twice what the pipelines manage offline, so the ratio measures the live loop
    out["recording_fps"] = fps = recording_rate(recording)
    out["speed"] = speed = float(
        min(SPEED_MAX, max(1.0, math.ceil(20 * out["offline"]["both_per_s"] / fps) / 10))
    )
    proc, url = _start_server(recording.parent, recording.name, port, models_dir=models)
    out.update(measure_pipelines(proc, url, play_s=play_s, speed=speed))
    out["ratio"] = out["page_fresh_per_s"] / max(out["offline"]["both_per_s"], 1e-9)
    out["pass_ratio_0_8"] = out["ratio"] >= 0.8
    out["pass_first_results_10s"] = out["both_first_results_s"] <= 10.0
    return out


def report_pipelines(r: dict[str, Any]) -> str:
    off = r["offline"]
    return "\n".join(
        [
            f"recording: {r['recording']}; models: {r['models_dir']}",
            f"offline, both pipelines in their own threads (default parameters): pose "
            f"{off['pose']['results_per_s']:.2f} results/s, tracker {off['tracker']['results_per_s']:.2f} "
            f"results/s; both: {off['both_per_s']:.2f} frames/s",
            f"dashboard: both first results {r['both_first_results_s']:.1f} s after ticking the two Run boxes "
            "(target <= 10)",
            f"dashboard, playing at {r.get('speed', 1.0):g}x ({r.get('speed', 1.0) * r.get('recording_fps', 10.0):.1f} "
            f"frames/s offered) with both pipelines on: {r['page_fresh_per_s']:.2f} fresh frames/s in "
            f"the browser ({r['page_fresh_frames']} in {r['play_s']:.1f} s); status lines "
            + ", ".join(f"{v:.2f}" for v in r["page_status_fresh_per_s"])
            + " fresh results/s",
            f"ratio page / offline: {r['ratio']:.2f}x   target >= 0.8",
            json.dumps({k: v for k, v in r.items() if k.startswith("pass_")}),
        ]
    )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--peer":
        serve_peer(Path(sys.argv[2]), int(sys.argv[3]))
