"""Subjective scores of a handover trial, as in Experiment 2 of the occlusion paper.

Four attributes of the robot's final pose are scored: arm ``height``, ``depth``, overall ``pose`` and
``object`` (hand width relative to the object). Each is 1 when right, 0.25 less per minor deviation
(a 2-5 cm height miss, a sizeable hand tilt), 0 when wrong: one of 0, 0.25, 0.5, 0.75, 1.

A trial is a recording or a frame span of one; it carries its attributes (pose type, object, height,
depth), prefilled from the recording's ``handover_studio.scenario`` metadata and editable, a note and
the rater's name. The summary is the paper's Table II (success rate in % per attribute: the mean
score x 100, and their average) and Fig. 5 (the same broken down by object, pose, height, depth).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from app.constants import META_SCENARIO
from app.labels.boxes import LabelError
from app.labels.store import LabelStore, LabelStoreError

ATTRIBUTES: tuple[str, ...] = ("height", "depth", "object", "pose")  # Table II's column order
GROUPS: tuple[str, ...] = ("object", "pose", "height", "depth")  # Fig. 5 (b)-(e)
MINOR_DEDUCTION = 0.25
VALID_SCORES = (0.0, 0.25, 0.5, 0.75, 1.0)
WHOLE = -1  # span_end of a trial that is the whole recording


def attribute_score(*, wrong: bool = False, minor_deviations: int = 0) -> float:
    """The score of one attribute: 0 if wrong, else ``1 - 0.25 * minor_deviations`` (never below 0)."""
    if minor_deviations < 0:
        raise LabelError(f"minor deviations must be >= 0, got {minor_deviations}")
    if wrong:
        return 0.0
    return max(0.0, 1.0 - MINOR_DEDUCTION * minor_deviations)


def check_score(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    v = float(value)
    if not any(abs(v - s) < 1e-9 for s in VALID_SCORES):
        raise LabelError(
            f"{name} score {value!r} must be one of 0, 0.25, 0.5, 0.75, 1 (1 minus 0.25 a deviation)"
        )
    return v


@dataclass(frozen=True)
class TrialScore:
    """The scores one rater gave one trial; ``None`` = not scored yet (left out of the rates)."""

    recording: str
    rater: str
    span_start: int = 0
    span_end: int = WHOLE
    height: float | None = None
    depth: float | None = None
    object: float | None = None
    pose: float | None = None
    note: str = ""
    attributes: Mapping[str, str] = field(default_factory=dict)  # pose, object, height, depth of the trial
    author: str = ""
    t_ns: int = 0

    def __post_init__(self) -> None:
        if not self.rater.strip():
            raise LabelError(f"a score of {self.recording} needs the rater's name")
        for a in ATTRIBUTES:
            object.__setattr__(self, a, check_score(a, getattr(self, a)))
        if self.span_end != WHOLE and self.span_end < self.span_start:
            raise LabelError(f"trial span {self.span_start}..{self.span_end} of {self.recording} is empty")
        object.__setattr__(self, "attributes", {g: str(self.attributes.get(g, "")) for g in GROUPS})

    def score(self, attribute: str) -> float | None:
        return getattr(self, attribute)  # type: ignore[no-any-return]

    @property
    def trial(self) -> str:
        return (
            self.recording
            if self.span_end == WHOLE
            else f"{self.recording}[{self.span_start}:{self.span_end}]"
        )


def trial_attributes_from_metadata(metadata: Mapping[str, Mapping[str, str]]) -> dict[str, str]:
    """Pose type, object, height, depth from a recording's ``META_SCENARIO`` metadata (missing -> "")."""
    meta = metadata.get(META_SCENARIO, {})
    return {g: str(meta.get(g, "")) for g in GROUPS}


# --- storage --------------------------------------------------------------------------------------
def save_score(store: LabelStore, score: TrialScore) -> TrialScore:
    """Insert or replace ``score`` (one edit, undoable) and return it as stored."""
    key = {"span_start": score.span_start, "span_end": score.span_end, "rater": score.rater}
    values: dict[str, Any] = {a: score.score(a) for a in ATTRIBUTES}
    values["note"] = score.note
    for g in GROUPS:
        values[f"attr_{g}"] = score.attributes.get(g, "")
    store.put_score_row(score.recording, key, values, op="score")
    return next(
        s
        for s in load_scores(store, score.recording)
        if s.rater == score.rater and s.span_start == score.span_start and s.span_end == score.span_end
    )


def delete_score(
    store: LabelStore, recording: str, rater: str, span_start: int = 0, span_end: int = WHOLE
) -> None:
    store.put_score_row(
        recording, {"span_start": span_start, "span_end": span_end, "rater": rater}, None, op="delete score"
    )


def load_scores(store: LabelStore, recording: str | None = None) -> list[TrialScore]:
    """The stored scores (of ``recording``, or all); a row that is not a valid score (written by
    something else) raises :class:`LabelStoreError` naming the database and the row."""
    out = []
    for r in store.score_rows(recording):
        try:
            out.append(_score_from_row(r))
        except (LabelError, TypeError, ValueError, AttributeError) as e:
            raise LabelStoreError(
                f"labels database {store.db_path}: the score of {r.get('recording')!r} by "
                f"{r.get('rater')!r} is damaged ({e})"
            ) from e
    return out


def _score_from_row(r: dict[str, Any]) -> TrialScore:
    return TrialScore(
        recording=r["recording"],
        rater=r["rater"],
        span_start=int(r["span_start"]),
        span_end=int(r["span_end"]),
        height=r["height"],
        depth=r["depth"],
        object=r["object"],
        pose=r["pose"],
        note=r["note"],
        attributes={g: r[f"attr_{g}"] for g in GROUPS},
        author=r["author"],
        t_ns=int(r["t_ns"]),
    )


# --- summary --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Rates:
    """Success rates in % (mean score x 100) per attribute, their average, and the trial count."""

    n: int
    rates: dict[str, float]  # attribute -> % (NaN when no trial scored it)

    @property
    def average(self) -> float:
        vals = [v for v in self.rates.values() if not math.isnan(v)]
        return sum(vals) / len(vals) if vals else float("nan")


@dataclass(frozen=True)
class ScoreSummary:
    overall: Rates  # Table II, Fig. 5 (a)
    by: dict[str, dict[str, Rates]]  # group attribute -> value -> rates (Fig. 5 (b)-(e))


def rates(scores: Iterable[TrialScore]) -> Rates:
    scores = list(scores)
    out = {}
    for a in ATTRIBUTES:
        vals = [s.score(a) for s in scores if s.score(a) is not None]
        out[a] = 100.0 * sum(v for v in vals if v is not None) / len(vals) if vals else float("nan")
    return Rates(len(scores), out)


def summarize(scores: Sequence[TrialScore]) -> ScoreSummary:
    """Table II and the Fig. 5 breakdowns of a set of scores (each score is one trial instance)."""
    by: dict[str, dict[str, Rates]] = {}
    for g in GROUPS:
        values = sorted({s.attributes.get(g, "") for s in scores})
        by[g] = {v or "(unset)": rates(s for s in scores if s.attributes.get(g, "") == v) for v in values}
    return ScoreSummary(rates(scores), by)


SUMMARY_COLUMNS = ("group", "value", "n", *ATTRIBUTES, "average")


def summary_rows(summary: ScoreSummary) -> list[dict[str, Any]]:
    """Rows ``group, value, n, height, depth, object, pose, average`` (group "all" = Table II)."""

    def row(group: str, value: str, r: Rates) -> dict[str, Any]:
        return {
            "group": group,
            "value": value,
            "n": r.n,
            **{a: r.rates[a] for a in ATTRIBUTES},
            "average": r.average,
        }

    rows = [row("all", "all", summary.overall)]
    for g, table in summary.by.items():
        rows += [row(g, v, r) for v, r in table.items()]
    return rows


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.2f}"
    return str(v)


def summary_csv(summary: ScoreSummary) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SUMMARY_COLUMNS)
    for r in summary_rows(summary):
        w.writerow([_fmt(r[c]) for c in SUMMARY_COLUMNS])
    return buf.getvalue()


SCORE_COLUMNS = (
    "recording",
    "span_start",
    "span_end",
    "rater",
    *ATTRIBUTES,
    "note",
    *(f"attr_{g}" for g in GROUPS),
    "author",
    "t_ns",
)


def scores_csv(scores: Sequence[TrialScore]) -> str:
    """One row per trial score (what ``scores export`` writes); empty cell = not scored."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(SCORE_COLUMNS)
    for s in scores:
        d = asdict(s)
        for g in GROUPS:
            d[f"attr_{g}"] = s.attributes.get(g, "")
        w.writerow(["" if d[c] is None else d[c] for c in SCORE_COLUMNS])
    return buf.getvalue()


def table_text(summary: ScoreSummary) -> str:
    """A plain-text table: Table II then the breakdowns (for the terminal and the dashboard)."""
    lines = [f"{'group':8} {'value':18} {'n':>4} " + " ".join(f"{a:>7}" for a in (*ATTRIBUTES, "average"))]
    for r in summary_rows(summary):
        vals = " ".join(f"{_fmt(r[a]) or '-':>7}" for a in (*ATTRIBUTES, "average"))
        lines.append(f"{r['group']:8} {str(r['value'])[:18]:18} {r['n']:>4} {vals}")
    return "\n".join(lines)


def plot_summary(summary: ScoreSummary, path: str | Path | None = None, *, title: str = "") -> bytes:
    """Fig. 5 as a PNG: (a) overall, (b)-(e) by object, pose, height, depth; returns the PNG bytes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = ["#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b2"]
    fig, axes = plt.subplots(1, 5, figsize=(20, 4), constrained_layout=True)
    panels: list[tuple[str, dict[str, Rates]]] = [("(a) Overall", {"all": summary.overall})]
    panels += [(f"({'bcde'[i]}) By {g}", summary.by[g]) for i, g in enumerate(GROUPS)]
    for ax, (name, table) in zip(axes, panels, strict=True):
        labels = list(table)
        series = [*ATTRIBUTES, "average"]
        width = 0.8 / len(series)
        for j, a in enumerate(series):
            ys = [table[v].average if a == "average" else table[v].rates[a] for v in labels]
            ys = [0.0 if math.isnan(y) else y for y in ys]
            ax.bar([i + (j - 2) * width for i in range(len(labels))], ys, width, label=a, color=colors[j])
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right")
        ax.set_ylim(0, 100)
        ax.set_title(name)
        ax.set_ylabel("success rate (%)")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8)
    if title:
        fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    data = buf.getvalue()
    if path is not None:
        Path(path).write_bytes(data)
    return data
