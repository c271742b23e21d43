"""``handover-studio info REC.mcap``: topics, roles, duration and frame count of a recording."""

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
    for name, md in info["metadata"].items():
        items = []
        for k, v in md.items():
            first = v.splitlines()[0] if v else ""
            items.append(f"{k}={first[:60]}" + ("..." if len(first) > 60 or "\n" in v else ""))
        lines.append(f"  metadata {name}: " + ", ".join(items))
    for p in info["problems"]:
        lines.append(f"  problem: {p}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from app.recording import Recording

    with Recording.open(args.recording, roles=parse_roles(args.role) or None) as rec:
        info = summary(rec)
    print(json.dumps(info, indent=2) if args.json else format_table(info))
    return 0
