"""How far to trust one Siamese result: a logistic model, learned on labelled real clips, of whether the
Siamese box's centre (and, apart, its size) is nearer the truth than the filter's box it was searched
from.

NanoTrack's own score is about 1.0 wherever its box lands on real clips, right or wrong, so the score
alone cannot weigh a result. The evidence of one result (:func:`evidence`) is the verification margins
(``ThorMemory.verify``: which box looks more like the object's templates) and the geometry of the
Siamese box against the filter's (its shift, its change of area and aspect, their overlap, the
filter's speed). Each model's log-odds ``z`` scales the Siamese's R by ``exp(-z)`` within [1/4, 4]:
``z > 0`` (the Siamese box is likely the better one) pulls harder, ``z < 0`` pulls less, and a model of
zeros is the tracker without it. The verification's hand-set rule (``siamese_verify``) is the special
case ``z = margin / scale``.

:func:`fit` is an L2-regularised logistic regression (Newton's method), each example weighted by how
much the choice matters (the difference of the two boxes' errors). ``app.eval.siamese_quality``
collects the examples on the real clips, fits, and scores the model clip by clip, each clip by a model
fitted without it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipelines.common.boxes import iou_pair
from pipelines.common.errors import HandoverStudioError

FEATURES: tuple[str, ...] = (
    "margin_position",  # ThorMemory.verify: the Siamese's centre over the filter's
    "margin_size",  # ... its size over the filter's at the Siamese's centre
    "shift",  # centre distance, in the filter box's sides
    "log_area",  # log(Siamese area / filter area)
    "abs_log_area",
    "log_aspect",  # log(Siamese w/h / filter w/h)
    "abs_log_aspect",
    "iou",  # Siamese box with the filter's
    "speed",  # the filter's speed, box sides a second
    "score_gap",  # -log10(1 - NanoTrack score), clipped to [0, 6]
)
VERSION = 1
SIZE_TRUST_LOGIT = 0.4
"""A result whose size log-odds reach this hands the size to the Siamese (the flow measures velocity
alone), as ``siamese_verify_size = 0.02`` does at ``siamese_verify = 0.05``."""
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "weights" / "siamese_quality.json"


def _side(box: np.ndarray) -> float:
    return math.sqrt(max(float(box[2]) * float(box[3]), 1.0))


def evidence(
    box_xywh: np.ndarray,
    hint_xywh: np.ndarray,
    margins: tuple[float, float],
    score: float,
    speed_px_s: float,
) -> np.ndarray:
    """One Siamese result's features (``FEATURES``): its box and the filter's box it searched from."""
    b, h = np.asarray(box_xywh, np.float64), np.asarray(hint_xywh, np.float64)
    side = _side(h)
    shift = float(np.hypot(b[0] + b[2] / 2 - h[0] - h[2] / 2, b[1] + b[3] / 2 - h[1] - h[3] / 2)) / side
    log_area = math.log(max(b[2] * b[3], 1.0) / max(h[2] * h[3], 1.0))
    log_aspect = math.log((max(b[2], 1e-3) / max(b[3], 1e-3)) / (max(h[2], 1e-3) / max(h[3], 1e-3)))
    gap = min(max(-math.log10(max(1.0 - float(score), 1e-6)), 0.0), 6.0)
    return np.array(
        [
            margins[0],
            margins[1],
            shift,
            log_area,
            abs(log_area),
            log_aspect,
            abs(log_aspect),
            iou_pair(b, h),
            speed_px_s / side,
            gap,
        ]
    )


def box_errors(box_xywh: np.ndarray, truth_xywh: np.ndarray) -> tuple[float, float]:
    """``(centre error in the truth's sides, size error |log w ratio| + |log h ratio|)`` of a box."""
    b, t = np.asarray(box_xywh, np.float64), np.asarray(truth_xywh, np.float64)
    side = _side(t)
    c = float(np.hypot(b[0] + b[2] / 2 - t[0] - t[2] / 2, b[1] + b[3] / 2 - t[1] - t[3] / 2)) / side
    s = abs(math.log(max(b[2], 1e-3) / max(t[2], 1e-3))) + abs(math.log(max(b[3], 1e-3) / max(t[3], 1e-3)))
    return c, s


@dataclass(frozen=True)
class Logistic:
    """``z = w . (x - mean) / std + b``: the log-odds that the Siamese is the nearer box."""

    weights: np.ndarray
    bias: float
    mean: np.ndarray
    std: np.ndarray

    def logit(self, x: np.ndarray) -> float:
        return float(self.weights @ ((np.asarray(x, np.float64) - self.mean) / self.std) + self.bias)

    def as_dict(self) -> dict[str, object]:
        return {
            "weights": [float(v) for v in self.weights],
            "bias": float(self.bias),
            "mean": [float(v) for v in self.mean],
            "std": [float(v) for v in self.std],
        }

    @staticmethod
    def zero(n: int = len(FEATURES)) -> Logistic:
        """Log-odds 0 everywhere: R unchanged, the size never handed over."""
        return Logistic(np.zeros(n), 0.0, np.zeros(n), np.ones(n))


@dataclass(frozen=True)
class QualityModel:
    """The two models, the centre's and the size's, and what they were fitted on."""

    position: Logistic
    size: Logistic
    trained_on: tuple[str, ...] = ()

    def factors(self, x: np.ndarray) -> tuple[float, float, bool]:
        """``(factor on the centre's R, factor on the size's R, size handed to the Siamese)``."""
        zp, zs = self.position.logit(x), self.size.logit(x)
        g = lambda z: float(np.clip(math.exp(-float(np.clip(z, -10, 10))), 0.25, 4.0))  # noqa: E731
        return g(zp), g(zs), zs >= SIZE_TRUST_LOGIT

    def save(self, path: Path) -> None:
        data = {
            "version": VERSION,
            "features": list(FEATURES),
            "position": self.position.as_dict(),
            "size": self.size.as_dict(),
            "trained_on": list(self.trained_on),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        tmp.replace(path)

    @staticmethod
    def zero() -> QualityModel:
        return QualityModel(Logistic.zero(), Logistic.zero())


def load(path: str | Path) -> QualityModel:
    """A saved :class:`QualityModel`; "default" is the one fitted on every labelled real clip."""
    p = DEFAULT_MODEL_PATH if str(path) == "default" else Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as e:
        raise HandoverStudioError(f"Siamese quality model {p}: cannot read it ({e.strerror})") from None
    except json.JSONDecodeError as e:
        raise HandoverStudioError(f"Siamese quality model {p}: not JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(data, dict) or data.get("features") != list(FEATURES):
        raise HandoverStudioError(
            f"Siamese quality model {p}: its features are not this tracker's {FEATURES}"
        )

    def part(name: str) -> Logistic:
        d = data.get(name)
        try:
            w, m, s = (np.asarray(d[k], np.float64) for k in ("weights", "mean", "std"))  # type: ignore[index]
            b = float(d["bias"])  # type: ignore[index]
        except (KeyError, TypeError, ValueError):
            raise HandoverStudioError(f"Siamese quality model {p}: its {name!r} model is malformed") from None
        n = len(FEATURES)
        if (
            w.shape != (n,)
            or m.shape != (n,)
            or s.shape != (n,)
            or not (np.all(np.isfinite(w)) and np.all(np.isfinite(m)) and np.all(s > 0) and math.isfinite(b))
        ):
            raise HandoverStudioError(f"Siamese quality model {p}: its {name!r} model is malformed")
        return Logistic(w, b, m, s)

    trained = data.get("trained_on", [])
    return QualityModel(part("position"), part("size"), tuple(str(t) for t in trained))


def fit(X: np.ndarray, y: np.ndarray, w: np.ndarray | None = None, *, l2: float = 1.0) -> Logistic:
    """L2-regularised logistic regression of ``y`` (0/1) on ``X`` (n, d), examples weighted ``w``
    (normalised to mean 1), by Newton's method on standardised features (the bias not penalised)."""
    X = np.asarray(X, np.float64)
    y = np.asarray(y, np.float64)
    n, d = X.shape
    if n == 0:
        raise HandoverStudioError("no examples to fit the Siamese quality model on")
    wt = np.ones(n) if w is None else np.asarray(w, np.float64)
    wt = wt / max(float(wt.mean()), 1e-12)
    mean = X.mean(axis=0)
    std = X.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    Z = np.hstack([(X - mean) / std, np.ones((n, 1))])
    beta = np.zeros(d + 1)
    reg = np.full(d + 1, l2)
    reg[-1] = 0.0
    for _ in range(50):
        p = 1.0 / (1.0 + np.exp(-np.clip(Z @ beta, -30, 30)))
        grad = Z.T @ (wt * (p - y)) + reg * beta
        hess = (Z * (wt * p * (1 - p))[:, None]).T @ Z + np.diag(reg + 1e-9)
        step = np.linalg.solve(hess, grad)
        beta -= step
        if float(np.max(np.abs(step))) < 1e-8:
            break
    return Logistic(beta[:-1].copy(), float(beta[-1]), mean, std)


def fit_model(
    X: np.ndarray,
    errors_siamese: np.ndarray,
    errors_filter: np.ndarray,
    *,
    l2: float = 1.0,
    trained_on: tuple[str, ...] = (),
) -> QualityModel:
    """Both models from examples ``X`` and each box's ``(centre, size)`` errors (n, 2) against the truth:
    the label is "the Siamese's error is the smaller", the weight the two errors' difference."""
    es, ef = np.asarray(errors_siamese, np.float64), np.asarray(errors_filter, np.float64)
    parts = []
    for j in range(2):
        diff = ef[:, j] - es[:, j]
        # a choice between two boxes that are both far off matters no more than one at a side's error
        parts.append(fit(X, (diff > 0).astype(float), np.clip(np.abs(diff), 1e-3, 1.0), l2=l2))
    return QualityModel(parts[0], parts[1], tuple(trained_on))
