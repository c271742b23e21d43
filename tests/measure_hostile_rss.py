"""Peak memory of the CLI and the dashboard on the hostile recordings of :mod:`tests.hostile`.

``python -m tests.measure_hostile_rss`` builds the recordings in a temporary folder, runs each command in
its own process (``info``, ``track``, ``pose``, ``labels show``) and reads that process's peak RSS from
``os.wait4``; for ``serve`` it starts the dashboard, opens the hostile recording in one tab (twice) while a
second tab steps through another recording, and reports the server's peak RSS and that tab's slowest step.
It prints one row per run: case, command, exit code, the last line the command printed, peak RSS.

Options: ``--cases png_30k,raw_100k`` (default: all), ``--commands info,labels-show`` (default: all five),
``--max-image-pixels N`` (passed to every command), ``--repo DIR`` (run the commands of another checkout, e.g.
``git archive`` of an older commit, with this one's fixtures, to compare; it may need gigabytes).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_repo = REPO  # where the commands run from (--repo)
COMMANDS = ("info", "track", "pose", "labels-show", "serve")


@dataclass(frozen=True)
class Run:
    case: str
    command: str
    exit_code: int
    message: str  # the last line printed (stderr, else stdout)
    peak_rss_mb: float
    seconds: float
    note: str = ""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["HANDOVER_STUDIO_STRICT"] = "0"  # as a user runs it: bad messages are warnings, not exceptions
    env["PYTHONPATH"] = str(_repo)
    models = REPO.parent / "shared" / "models"
    if models.is_dir():
        env.setdefault("HANDOVER_STUDIO_MODELS", str(models))
    return env


def _last_line(text: str) -> str:
    """The command's own error line if it printed one, else its last line."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    own = [ln for ln in lines if ln.startswith("handover-studio ") or ln.startswith("Traceback")]
    return own[-1] if own else (lines[-1] if lines else "")


def run_cli(args: list[str], *, cwd: Path, timeout: float = 600.0) -> tuple[int, str, str, float, float]:
    """``(exit code, stdout, stderr, peak RSS MB, seconds)`` of ``python -m app.cli ARGS`` in its own process,
    started by :mod:`tests.rss_launch` so that its peak RSS is its own, not this process's."""
    out, err, result = cwd / "stdout.txt", cwd / "stderr.txt", cwd / "rss.txt"
    result.unlink(missing_ok=True)
    t0 = time.monotonic()
    with open(out, "wb") as fo, open(err, "wb") as fe:
        launcher = subprocess.Popen(
            [sys.executable, "-m", "tests.rss_launch", str(result), sys.executable, "-m", "app.cli", *args],
            cwd=_repo, stdout=fo, stderr=fe, env=_env(), start_new_session=True,
        )  # fmt: skip
        try:
            launcher.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(launcher.pid, signal.SIGKILL)
            launcher.wait()
    seconds = time.monotonic() - t0
    try:
        kb, code = (int(v) for v in result.read_text().split())
    except (OSError, ValueError):
        kb, code = 0, -int(signal.SIGKILL)  # killed at the timeout
    return code, out.read_text(errors="replace"), err.read_text(errors="replace"), kb / 1024.0, seconds


def cli_args(command: str, recording: Path, work: Path, limit: str | None) -> list[str]:
    extra = ["--max-image-pixels", limit] if limit else []
    if command == "info":
        return ["info", str(recording), *extra]
    if command == "track":
        return ["track", str(recording), "--out", str(work / "track"), *extra]
    if command == "pose":
        return ["pose", str(recording), "--out", str(work / "pose"), *extra]
    if command == "labels-show":
        return ["labels", "show", str(recording), *extra]
    raise ValueError(command)


def measure_cli(case: str, command: str, recording: Path, work: Path, limit: str | None = None) -> Run:
    work.mkdir(parents=True, exist_ok=True)
    code, out, err, rss, secs = run_cli(cli_args(command, recording, work, limit), cwd=work)
    problems = [ln.strip() for ln in out.splitlines() if ln.strip().startswith("problem:")]
    own = _last_line(err)
    message = own if own.startswith(("handover-studio ", "Traceback")) or not problems else problems[0]
    return Run(case, command.replace("-", " "), code, message or _last_line(out), rss, secs)


def measure_serve(case: str, recording: Path, work: Path, limit: str | None = None) -> Run:
    """The dashboard on a folder holding ``recording`` and a good one: tab A opens ``recording`` twice (the
    good one between), tab B steps through the good one meanwhile. Peak RSS of the server process."""
    from app.server.bench import peak_rss_mb
    from tests.server_support import ViserTestClient, write_recording

    root = work / "recordings"
    root.mkdir(parents=True, exist_ok=True)
    write_recording(root / "sample.mcap", frames=40, width=320, height=240)
    target = root / recording.name
    target.write_bytes(recording.read_bytes())
    log = work / "serve.log"
    extra = ["--max-image-pixels", limit] if limit else []
    t0 = time.monotonic()
    with open(log, "wb") as fo:
        proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--recordings", str(root), "--port", "0",
             "--open", "sample.mcap", "--overlays", "off", *extra],
            cwd=_repo, stdout=fo, stderr=subprocess.STDOUT, env=_env(),
        )  # fmt: skip
    clients: list[ViserTestClient] = []
    note, message, code = "", "", -1
    try:
        port = None
        deadline = time.monotonic() + 180
        while port is None and time.monotonic() < deadline and proc.poll() is None:
            m = re.search(r"dashboard: \S*?:(\d+)", log.read_text(errors="replace"))
            port = int(m.group(1)) if m else None
            time.sleep(0.1)
        if port is None:
            raise RuntimeError(f"the dashboard did not start: {_last_line(log.read_text(errors='replace'))}")
        a, b = ViserTestClient(port), ViserTestClient(port)
        clients += [a, b]
        a.wait_for(a.image_updates, timeout=60, what="tab A's first frame")
        b.wait_for(b.image_updates, timeout=60, what="tab B's first frame")

        def notes() -> list[str]:
            return [
                f"{m['props']['title']}: {m['props']['body']}" for m in a.of_type("NotificationShowMessage")
            ]

        def frame_of(c: ViserTestClient) -> int:
            s = next((m for m in c.markdowns() if m.startswith("**Frame")), "")
            return int(s.split("**Frame ", 1)[1].split(" ", 1)[0]) if s else -1

        steps: list[float] = []

        def step_b() -> None:
            want = frame_of(b) + 1
            t = time.monotonic()
            b.click("Transport", "+1")
            b.wait_for(lambda: frame_of(b) == want, timeout=60, what=f"tab B at frame {want}")
            steps.append(time.monotonic() - t)

        for name in (target.name, "sample.mcap", target.name):
            seen = len(notes())
            a.set_value("Open path", name)
            time.sleep(0.05)
            a.click("Open")
            for _ in range(3):  # tab B keeps stepping while A opens and shows it
                step_b()
            if name == target.name:
                a.wait_for(lambda: len(notes()) > seen, timeout=60, what="a notification")  # noqa: B023
        said = notes()
        message = next((n for n in said if "declares" in n), said[-1] if said else "")
        code = 0 if proc.poll() is None else int(proc.returncode or 0)
        note = f"tab B: {len(steps)} steps while A opened it twice, slowest {max(steps) * 1e3:.0f} ms"
    finally:
        for c in clients:
            c.close()
        # the server's own high-water mark (wait4's would start from this process's memory: see
        # tests/rss_launch.py); it is still running here
        peak_mb = peak_rss_mb(proc.pid)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        proc.wait()
    return Run(case, "serve", code, message, peak_mb, time.monotonic() - t0, note)


def measure(cases: list[str], commands: list[str], folder: Path, limit: str | None = None) -> list[Run]:
    from tests.hostile import BUILDERS

    runs: list[Run] = []
    for case in cases:
        build = BUILDERS[case]
        rec = build(folder / case / f"{case}.mcap")
        for command in commands:
            work = folder / case / command
            if command == "serve":
                run = measure_serve(case, rec, work, limit)
            else:
                run = measure_cli(case, command, rec, work, limit)
            runs.append(dataclasses.replace(run, message=run.message.replace(f"{rec.parent}/", "")))
            print(format_row(runs[-1]), flush=True)
    return runs


HEADER = f"{'case':<18} {'command':<12} {'exit':>4}  {'peak RSS MB':>11}  message"


def format_row(r: Run) -> str:
    msg = r.message if len(r.message) <= 200 else r.message[:197] + "..."
    note = f"  [{r.note}]" if r.note else ""
    return f"{r.case:<18} {r.command:<12} {r.exit_code:>4}  {r.peak_rss_mb:>11.0f}  {msg}{note}"


def main(argv: list[str] | None = None) -> int:
    from tests.hostile import BUILDERS as CASES

    p = argparse.ArgumentParser(prog="python -m tests.measure_hostile_rss", description=__doc__)
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of: {', '.join(CASES)}")
    p.add_argument(
        "--commands", default=",".join(COMMANDS), help=f"comma-separated, of: {', '.join(COMMANDS)}"
    )
    p.add_argument("--max-image-pixels", default=None, help="passed to every command")
    p.add_argument(
        "--repo", type=Path, default=REPO, help="the checkout whose commands run (default: this one)"
    )
    args = p.parse_args(argv)
    global _repo
    _repo = args.repo.resolve()
    cases = [c for c in args.cases.split(",") if c]
    commands = [c for c in args.commands.split(",") if c]
    bad = [c for c in cases if c not in CASES] + [c for c in commands if c not in COMMANDS]
    if bad:
        p.error(f"unknown case or command: {', '.join(bad)}")
    with tempfile.TemporaryDirectory(prefix="hostile-rss-") as d:
        print(HEADER, flush=True)
        measure(cases, commands, Path(d), args.max_image_pixels)
    return 0


if __name__ == "__main__":
    sys.exit(main())
