"""``python -m tests.rss_launch RESULT CMD...``: run CMD, then write ``"<peak RSS kB> <exit code>"`` to RESULT.

Why a launcher: on Linux a child's ``ru_maxrss`` starts from the memory of the process it was forked from
(the kernel folds the pre-exec address space's high-water mark in at exec). Forked straight from a test
process that has grown to gigabytes, every child would report those gigabytes. Forked from this small
process, the figure is the command's own.
"""

from __future__ import annotations

import os
import subprocess
import sys


def main() -> int:
    result, cmd = sys.argv[1], sys.argv[2:]
    proc = subprocess.Popen(cmd)
    _, status, usage = os.wait4(proc.pid, 0)
    with open(result, "w") as f:
        f.write(f"{usage.ru_maxrss} {os.waitstatus_to_exitcode(status)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
