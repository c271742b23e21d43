"""The field's own tools, for tests that read our exports back with them.

pycocotools, motmetrics, got10k (+ six) and mcap are dev extras of the project's venv. datumaro 1.13
needs numpy >= 2.2 and its own OpenCV, which clash with the project's pins, so it lives in a venv of its
own, ``.venv/datumaro-env`` (``make dev`` makes it; :func:`datumaro_python` makes it on first use when
it is missing, from PyPI), and tests drive it by subprocess with :func:`datumaro_convert`.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DATUMARO_ENV = Path(os.environ.get("HANDOVER_STUDIO_DATUMARO_ENV", REPO / ".venv" / "datumaro-env"))
DATUMARO_SPEC = "datumaro>=1.13,<2"

_CONVERT = """
import sys
import datumaro as dm
src, src_fmt, dst, dst_fmt = sys.argv[1:5]
dm.Dataset.import_from(src, src_fmt).export(dst, dst_fmt, save_media=False)
"""


_DUMP = """
import json
import sys
import datumaro as dm
ds = dm.Dataset.import_from(sys.argv[1], sys.argv[2])
cats = ds.categories().get(dm.AnnotationType.label)
out = []
for item in ds:
    for a in item.annotations:
        if a.type == dm.AnnotationType.bbox:
            attrs = {k: v if isinstance(v, (bool, int, float, str)) else str(v) for k, v in a.attributes.items()}
            out.append({"item": item.id, "frame": item.attributes.get("frame"), "bbox": list(a.get_bbox()),
                        "label": None if a.label is None else cats[a.label].name, "attributes": attrs})
print(json.dumps(out))
"""


def datumaro_python() -> Path:
    """The datumaro venv's interpreter (made when missing); skips the test when it cannot be had."""
    py = DATUMARO_ENV / "bin" / "python"
    if not py.is_file():
        try:
            subprocess.run([sys.executable, "-m", "venv", str(DATUMARO_ENV)], check=True, timeout=300)
            subprocess.run(
                [str(py), "-m", "pip", "install", "-q", DATUMARO_SPEC],
                check=True,
                timeout=1200,
                capture_output=True,
            )
        except (OSError, subprocess.SubprocessError) as e:
            pytest.skip(f"datumaro is not installed in {DATUMARO_ENV} and could not be installed: {e}")
    return py


def datumaro_boxes(src: Path, fmt: str) -> list[dict]:
    """The boxes ``datumaro`` reads from ``src`` as ``fmt``: item id, its ``frame`` attribute, the box
    ``[x, y, w, h]``, label name and attributes, one dict a box."""
    import json

    py = datumaro_python()
    res = subprocess.run([str(py), "-c", _DUMP, str(src), fmt], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout)


def datumaro_convert(src: Path, src_fmt: str, dst: Path, dst_fmt: str) -> Path:
    """``datumaro`` reads ``src`` as ``src_fmt`` and writes it to ``dst`` as ``dst_fmt`` (no media)."""
    py = datumaro_python()
    res = subprocess.run(
        [str(py), "-c", _CONVERT, str(src), src_fmt, str(dst), dst_fmt],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return dst
