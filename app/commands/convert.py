"""``handover-studio convert IN --out OUT.mcap``: ROS 1 bags and ROS 2 bag folders to MCAP (ROS 2 schemas)."""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "convert",
        help="convert a ROS 1 .bag or a ROS 2 bag folder to MCAP",
        description="Convert a ROS 1 .bag file or a ROS 2 bag folder to an MCAP file with ROS 2 schemas "
        "(through rosbags), readable by this tool and by Foxglove.",
    )
    p.add_argument("input", help="a ROS 1 .bag file or a ROS 2 bag folder")
    p.add_argument("--out", required=True, help="the .mcap file to write")
    p.add_argument("--topic", action="append", default=None, help="convert only this topic (repeatable)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.recording.convert import convert_bag

    stats = convert_bag(args.input, args.out, topics=args.topic)
    print(f"wrote {args.out}: {stats.messages} messages on {len(stats.topics)} topics")
    for topic, n in sorted(stats.topics.items()):
        print(f"  {topic}  {stats.msgtypes[topic]}  {n}")
    return 0
