"""The recordings benchmark: a generated >= 1 GB recording of 640x480 JPEG frames, then open+index time,
seek+decode time of random frames and peak RSS, each measured in a fresh subprocess, beside a peer
(plain ``mcap`` ``iter_decoded_messages`` with a time window, the documented way to seek with the library).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from app.constants import TOPIC_COLOR, TOPIC_COLOR_INFO, TOPIC_JOINTS
from pipelines.common.types import CameraModel, JointState

DEFAULT_DIR = Path("/tmp/handover-studio-bench")
WIDTH, HEIGHT, FPS = 640, 480, 30


def _textures(n: int, seed: int) -> list[bytes]:
    """``n`` distinct noisy, textured 640x480 JPEGs of about 100-200 KB each (quality 90)."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    out = []
    for k in range(n):
        base = np.stack(
            [
                127 + 60 * np.sin(xx / (7 + k % 5) + k) * np.cos(yy / (11 + k % 3)),
                127 + 60 * np.cos((xx + yy) / (13 + k % 7)),
                127 + 60 * np.sin(yy / (5 + k % 4) - k),
            ],
            axis=2,
        )
        noise = rng.normal(0, 30, (HEIGHT, WIDTH, 3))
        img = np.clip(base + noise, 0, 255).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(buf.tobytes())
    return out


def _with_comment(jpeg: bytes, text: bytes) -> bytes:
    """The same JPEG with a COM segment after SOI: a distinct, still valid file for each frame, for free."""
    return jpeg[:2] + b"\xff\xfe" + (len(text) + 2).to_bytes(2, "big") + text + jpeg[2:]


def generate(path: Path, size_gb: float, *, seed: int = 0) -> dict[str, Any]:
    """Write the benchmark recording (colour JPEG at 30 fps, CameraInfo at 1 Hz, joints at 30 Hz)."""
    from app.recording.writer import RecordingWriter

    target = int(size_gb * (1 << 30))
    jpegs = _textures(48, seed)
    camera = CameraModel(WIDTH, HEIGHT, np.array([[525.0, 0, 319.5], [0, 525.0, 239.5], [0, 0, 1]]))
    names = tuple(f"arm_joint_{j}" for j in range(14))
    tmp = path.with_name(path.name + ".partial")
    t0 = time.perf_counter()
    written = i = 0
    with RecordingWriter(tmp) as w:
        while written < target:
            t_ns = 1_700_000_000_000_000_000 + i * 1_000_000_000 // FPS
            data = _with_comment(jpegs[(i * 7) % len(jpegs)], b"frame %d" % i)
            w.write_compressed_image(TOPIC_COLOR, t_ns, data, frame_id="camera")
            if i % FPS == 0:
                w.write_camera_info(TOPIC_COLOR_INFO, t_ns, camera)
            w.write_joint_state(TOPIC_JOINTS, t_ns, JointState(names, np.full(14, 0.01 * (i % 100))))
            written += len(data)
            i += 1
    tmp.replace(path)
    return {"frames": i, "bytes": path.stat().st_size, "write_s": time.perf_counter() - t0}


def _peak_rss_mb() -> float:
    """Peak resident set of this process in MB. ``VmHWM`` is reset by exec, unlike ``ru_maxrss``, which
    inherits the high-water mark of the process that forked us (the generator, here)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def measure_ours(path: str, seeks: int, seed: int, cache_mb: int) -> dict[str, Any]:
    """Runs in a fresh process: open + index, then ``seeks`` random ``frame(i)`` (colour only)."""
    from app.recording.reader import Recording

    rss0 = _peak_rss_mb()
    t = time.perf_counter()
    rec = Recording.open(path, roles={"joints": "", "camera_info": ""}, cache_bytes=cache_mb << 20)
    open_s = time.perf_counter() - t
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(rec), seeks)
    times = []
    for i in idx:
        t = time.perf_counter()
        f = rec.frame(int(i))
        assert f.color is not None and f.color.shape == (HEIGHT, WIDTH, 3)
        times.append((time.perf_counter() - t) * 1e3)
    peak_rss = _peak_rss_mb()
    cache_mb_used = rec.cache_nbytes / 1e6
    rec.close()
    # and the full frame (colour + camera info + joints at-or-before) as the dashboard asks for it
    rec_all = Recording.open(path, cache_bytes=cache_mb << 20)
    full = []
    for i in rng.integers(0, len(rec_all), min(seeks, 100)):
        t = time.perf_counter()
        rec_all.frame(int(i))
        full.append((time.perf_counter() - t) * 1e3)
    # sequential playback, all roles, from a random start (what the dashboard's play button does)
    start = int(rng.integers(0, max(1, len(rec_all) - 300)))
    t = time.perf_counter()
    for i in range(start, min(start + 300, len(rec_all))):
        rec_all.frame(i)
    seq_ms = (time.perf_counter() - t) * 1e3 / min(300, len(rec_all) - start)
    rec_all.close()
    return {
        "sequential_ms": seq_ms,
        "sequential_start": start,
        "frames": len(rec),
        "open_s": open_s,
        "seek_ms": times,
        "full_frame_ms": full,
        "rss_before_open_mb": rss0,
        "peak_rss_mb": peak_rss,
        "cache_used_mb": cache_mb_used,
        "indexed_by": rec.indexed_by,
    }


def measure_peer(path: str, seeks: int, seed: int) -> dict[str, Any]:
    """Runs in a fresh process: plain ``mcap`` reader, seek by time window and decode the same frames."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rss0 = _peak_rss_mb()
    f = open(path, "rb")  # noqa: SIM115 - lives for the whole measurement
    t = time.perf_counter()
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    summary = reader.get_summary()
    assert summary is not None
    open_s = time.perf_counter() - t
    # the peer has no per-message index: the frame times come from our index (not timed)
    from app.recording.index import McapIndex

    idx = McapIndex(path)
    cid = next(c for c, ci in idx.index.items() if ci.channel.topic == TOPIC_COLOR)
    frame_times = idx.index[cid].log_time_ns.copy()
    idx.close()
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, len(frame_times), seeks)
    times = []
    for i in picks:
        t_ns = int(frame_times[int(i)])
        t = time.perf_counter()
        for _, _, _, msg in reader.iter_decoded_messages(
            topics=[TOPIC_COLOR], starting_at=t_ns, ending_before=t_ns + 1
        ):
            img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR_RGB)  # decoded as ours are
            assert img.shape == (HEIGHT, WIDTH, 3)
            break
        times.append((time.perf_counter() - t) * 1e3)
    peak = _peak_rss_mb()
    # sequential: iterate the colour topic from the same start frame and decode 300 frames
    start = int(rng.integers(0, max(1, len(frame_times) - 300)))
    n = min(300, len(frame_times) - start)
    t = time.perf_counter()
    for k, (_, _, _, msg) in enumerate(
        reader.iter_decoded_messages(topics=[TOPIC_COLOR], starting_at=int(frame_times[start]))
    ):
        cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR_RGB)
        if k + 1 >= n:
            break
    seq_ms = (time.perf_counter() - t) * 1e3 / n
    return {
        "open_s": open_s,
        "seek_ms": times,
        "rss_before_open_mb": rss0,
        "peak_rss_mb": peak,
        "sequential_ms": seq_ms,
    }


def _run_child(fn: str, *args: Any) -> dict[str, Any]:
    code = f"import json,sys; from app.recording import bench; print(json.dumps(bench.{fn}(*json.loads(sys.argv[1]))))"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    res = subprocess.run(
        [sys.executable, "-c", code, json.dumps(list(args))], capture_output=True, text=True, env=env
    )
    if res.returncode != 0:
        raise RuntimeError(f"benchmark child {fn} failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def run(
    size_gb: float, directory: Path, *, seeks: int, seed: int, cache_mb: int, keep: bool
) -> dict[str, Any]:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"bench_{size_gb:g}gb.mcap"
    gen: dict[str, Any] = {"reused": True}
    if not path.is_file() or path.stat().st_size < size_gb * (1 << 30) * 0.98:
        gen = generate(path, size_gb, seed=seed)
        gen["reused"] = False
    ours = _run_child("measure_ours", str(path), seeks, seed, cache_mb)
    peer = _run_child("measure_peer", str(path), seeks, seed)
    result = {
        "path": str(path),
        "file_gb": path.stat().st_size / (1 << 30),
        "generate": gen,
        "ours": ours,
        "peer": peer,
    }
    if not keep:
        path.unlink()
    return result


def report(r: dict[str, Any], cache_mb: int) -> str:
    o, p = r["ours"], r["peer"]

    def med(x: list[float]) -> float:
        return float(np.median(x))

    def p95(x: list[float]) -> float:
        return float(np.percentile(x, 95))

    gen = r["generate"]
    made = "reused" if gen.get("reused") else f"generated in {gen['write_s']:.1f} s"
    lines = [
        f"recording: {r['path']}  {r['file_gb']:.2f} GiB, {o['frames']} frames 640x480 JPEG ({made})",
        f"{'':34s}{'handover-studio':>18s}{'mcap iter (peer)':>18s}{'ratio':>9s}  target",
        f"{'open + index (s)':34s}{o['open_s']:18.3f}{p['open_s']:18.3f}{'':9s}  <= 5",
        f"{'seek+decode median (ms)':34s}{med(o['seek_ms']):18.2f}{med(p['seek_ms']):18.2f}"
        f"{med(p['seek_ms']) / med(o['seek_ms']):8.1f}x  <= 15",
        f"{'seek+decode p95 (ms)':34s}{p95(o['seek_ms']):18.2f}{p95(p['seek_ms']):18.2f}"
        f"{p95(p['seek_ms']) / p95(o['seek_ms']):8.1f}x",
        f"{'full frame (all roles) median (ms)':34s}{med(o['full_frame_ms']):18.2f}",
        f"{'sequential playback (ms/frame)':34s}{o['sequential_ms']:18.2f}{p['sequential_ms']:18.2f}"
        f"{p['sequential_ms'] / o['sequential_ms']:8.1f}x",
        f"{'peak RSS (MB)':34s}{o['peak_rss_mb']:18.1f}{p['peak_rss_mb']:18.1f}{'':9s}  <= 300",
        f"{'  of which before open (MB)':34s}{o['rss_before_open_mb']:18.1f}{p['rss_before_open_mb']:18.1f}",
        f"{'  decoded cache filled (MB)':34s}{o['cache_used_mb']:18.1f}",
        f"{len(o['seek_ms'])} random frames, cache {cache_mb} MB; indexed by {o['indexed_by']}; "
        "each column measured in its own fresh process (file in the page cache).",
    ]
    return "\n".join(lines)
