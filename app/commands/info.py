"""``handover-studio info REC.mcap``: topics, roles, cameras, duration and frame count of a recording.

Roles keep a camera together: depth and CameraInfo come from the colour stream's camera
(:mod:`app.recording.cameras`). A recording with several cameras lists each one's streams
(``hand``, ``frontleft``); ``--camera NAME`` takes the roles from that camera.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from app.commands._image_limit import add_max_image_pixels


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "info",
        help="show a recording's topics, roles, duration and frame count",
        description="Show a recording's topics (schema, encoding, count, rate, time range), the stream roles "
        "detected (or set with --role), duration and frame count.",
    )
    p.add_argument("recording", help="an .mcap file")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument(
        "--role",
        action="append",
        default=[],
        metavar="ROLE=TOPIC",
        help="override a detected role, e.g. --role color=/cam/image (repeatable; ROLE= drops it)",
    )
    p.add_argument(
        "--camera",
        default=None,
        metavar="NAME",
        help="take colour, depth and CameraInfo from this camera (a name the cameras line lists)",
    )
    add_max_image_pixels(p)
    p.set_defaults(func=run)


def parse_roles(items: list[str]) -> dict[str, str]:
    """``["color=/a", "depth="]`` -> ``{"color": "/a", "depth": ""}`` (shared by the commands that take --role)."""
    from app.recording.errors import RecordingError

    out: dict[str, str] = {}
    for item in items:
        role, sep, topic = item.partition("=")
        if not sep or not role:
            raise RecordingError(None, f"--role needs ROLE=TOPIC, got {item!r}")
        out[role.strip()] = topic.strip()
    return out


def summary(rec: Any) -> dict[str, Any]:
    """A JSON-ready description of an opened :class:`~app.recording.reader.Recording`."""
    return {
        "path": str(rec.path),
        "frames": len(rec),
        "duration_s": round(rec.duration_s, 6),
        "start_ns": rec.start_ns,
        "end_ns": rec.end_ns,
        "timeline_topic": rec.timeline_topic,
        "roles": dict(rec.roles),
        "indexed_by": rec.indexed_by,
        "problems": list(rec.problems),
        "metadata": rec.metadata,
        "cameras": [{"name": c.name, "streams": c.streams} for c in rec.cameras()],
        "topics": [
            {
                "name": t.name,
                "schema": t.schema,
                "encoding": t.encoding,
                "messages": t.message_count,
                "rate_hz": round(t.rate_hz, 3),
                "start_ns": t.start_ns,
                "end_ns": t.end_ns,
                "role": t.role,
                "skip_reason": t.skip_reason,
            }
            for t in rec.topics
        ],
    }


def format_table(info: dict[str, Any]) -> str:
    rows = [("topic", "schema", "enc", "msgs", "rate Hz", "start s", "end s", "role / skipped")]
    t0 = info["start_ns"]
    for t in info["topics"]:
        role = t["role"] or (f"skipped: {t['skip_reason']}" if t["skip_reason"] else "-")
        rows.append(
            (
                t["name"],
                t["schema"],
                t["encoding"],
                str(t["messages"]),
                f"{t['rate_hz']:.2f}",
                f"{(t['start_ns'] - t0) * 1e-9:.3f}" if t["messages"] else "-",
                f"{(t['end_ns'] - t0) * 1e-9:.3f}" if t["messages"] else "-",
                role,
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    lines = [
        f"{info['path']}",
        f"  frames: {info['frames']}   duration: {info['duration_s']:.3f} s   timeline: {info['timeline_topic'] or '-'}"
        f"   indexed by: {info['indexed_by']}",
        "",
    ]
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r[:-1], widths, strict=True)) + "  " + r[-1])
    if info["roles"]:
        lines += ["", "  roles: " + ", ".join(f"{k}={v}" for k, v in info["roles"].items())]
    if len(info.get("cameras", [])) > 1:
        for cam in info["cameras"]:
            streams = ", ".join(f"{kind} {' '.join(ts)}" for kind, ts in sorted(cam["streams"].items()))
            lines.append(f"  camera {cam['name']}: {streams}")
    for name, md in info["metadata"].items():
        items = []
        for k, v in md.items():
            first = v.splitlines()[0] if v else ""
            items.append(f"{k}={first[:60]}" + ("..." if len(first) > 60 or "\n" in v else ""))
        lines.append(f"  metadata {name}: " + ", ".join(items))
    for p in info["problems"]:
        lines.append(f"  problem: {p}")
    return "\n".join(lines)


def camera_roles(rec: Any, name: str) -> dict[str, str]:
    """Role overrides that take colour, depth and their CameraInfo from camera ``name`` of ``rec`` (the
    roles a camera lacks are dropped, never taken from another camera)."""
    from app.recording.errors import RecordingError

    cams = {c.name: c for c in rec.cameras()}
    if name not in cams:
        raise RecordingError(
            rec.path, f"--camera {name!r}: no such camera; cameras: {', '.join(cams) or 'none'}"
        )
    streams = cams[name].streams

    def best(topics: list[str], words: tuple[str, ...]) -> str:
        return max(topics, key=lambda t: (any(w in t.lower() for w in words), t)) if topics else ""

    color = best(streams.get("image", []), ("color", "colour", "rgb"))
    depth = best(streams.get("depth", []), ("aligned",))
    infos = streams.get("camera_info", [])
    depth_infos = [t for t in infos if "depth" in t.lower()]
    return {
        "color": color,
        "depth": depth,
        "camera_info": best([t for t in infos if t not in depth_infos] or infos, ("color", "rgb"))
        if color
        else "",
        "depth_camera_info": best(depth_infos, ()) if depth else "",
    }


def run(args: argparse.Namespace) -> int:
    from app.recording import Recording

    roles = parse_roles(args.role)
    if args.camera:
        with Recording.open(args.recording) as rec:
            roles = {**camera_roles(rec, args.camera), **roles}
    with Recording.open(args.recording, roles=roles or None) as rec:
        info = summary(rec)
    print(json.dumps(info, indent=2) if args.json else format_table(info))
    return 0
