"""``handover-studio bench-pose``: the occlusion paper's Experiment 1 on the generated grid.

Trains the four models of Table I (pose only, segmentation only, pose + segmentation, full multimodal) on
the training participants (10) and tests on the others (5); prints Table I (MAE, RMSE, RT) and the Fig. 3
breakdowns by object, pose, height and depth (table + PNG); measures RT with mediapipe keypoints on the
test frames and the DNN's inference time; runs the whole pipeline on the real CORSMAL clip and reports
how often keypoints and an object mask were found.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from app.cache_dir import mark_cache_dir
from app.commands._args import add_engine_args, engine_from_args, nonnegative_int, positive_int
from app.commands.train_pose import add_pipeline_args, add_train_args, pipeline_config, train_config

if TYPE_CHECKING:
    from app.generate.scenes.grid import GridConfig

ABLATIONS: tuple[tuple[str, str], ...] = (
    ("Pose Only", "angles"),
    ("Segmentation Only", "mask"),
    ("Pose + Segmentation", "angles,mask"),
    ("Multimodal (full)", "angles,mask,descriptor"),
)
BREAKDOWNS: tuple[str, ...] = ("object", "pose", "height", "depth")
#: stages each model needs at run time (RT column of Table I)
RT_STAGES: dict[str, tuple[str, ...]] = {
    "angles": ("defisheye", "keypoints", "angles", "dnn"),
    "mask": ("defisheye", "keypoints", "angles", "segmentation", "mask", "dnn"),
    "angles,mask": ("defisheye", "keypoints", "angles", "segmentation", "mask", "dnn"),
    "angles,mask,descriptor": (
        "defisheye",
        "keypoints",
        "angles",
        "segmentation",
        "mask",
        "descriptor",
        "dnn",
        "map_back",
    ),
}


def register(sub: Any) -> None:
    p: argparse.ArgumentParser = sub.add_parser(
        "bench-pose",
        help="Table I and Fig. 3 of the occlusion paper on the generated grid, RT, CORSMAL clip",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--grid", default="recordings/grid", metavar="DIR", help="the grid recordings (generated if empty)"
    )
    p.add_argument(
        "--participants",
        type=positive_int,
        default=15,
        help="participants to generate when the grid is empty",
    )
    p.add_argument("--train-participants", type=positive_int, default=10)
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--epochs", type=positive_int, default=100)
    p.add_argument("--out", default="bench/pose", metavar="DIR", help="tables, PNG and JSON go here")
    p.add_argument("--cache", default=None, metavar="DIR", help="feature cache folder")
    add_engine_args(p)
    p.add_argument(
        "--rt-frames", type=nonnegative_int, default=40, help="test frames timed with mediapipe keypoints"
    )
    p.add_argument("--corsmal", default="../shared/data/corsmal/handover_c1.mp4", metavar="MP4")
    p.add_argument("--save-default", default=None, metavar="MODEL.pt", help="also save the full model here")
    p.add_argument(
        "--cv-folds",
        type=int,
        default=0,
        metavar="K",
        help="instead of the test run: K-fold cross-validation of the four models over the training "
        "participants only (grouped by participant), written to OUT/cv.json and OUT/cv.md",
    )
    add_train_args(p)
    add_pipeline_args(p, default_keypoints="topic")
    p.set_defaults(func=run)


def split_by_participant(participants: np.ndarray, n_train: int) -> tuple[np.ndarray, list[str], list[str]]:
    """Boolean train mask: the first ``n_train`` participants (sorted naturally) train, the rest test."""
    from pipelines.common.errors import HandoverStudioError

    names = sorted({str(p) for p in participants}, key=lambda s: (len(s), s))
    if len(names) <= n_train:
        raise HandoverStudioError(
            f"need more than {n_train} participants to split, found {len(names)}: {names}"
        )
    train_names = names[:n_train]
    return np.isin(participants, train_names), train_names, names[n_train:]


def breakdown(pred: np.ndarray, gt: np.ndarray, attr: np.ndarray) -> dict[str, dict[str, float]]:
    from pipelines.occlusion_pose.train import joint_errors_deg

    out = {}
    for v in sorted(set(attr.tolist())):
        k = attr == v
        out[str(v)] = {**joint_errors_deg(pred[k], gt[k]), "frames": int(k.sum())}
    return out


def plot_fig3(path: Path, results: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ["overall", *BREAKDOWNS]
    fig, axes = plt.subplots(2, len(cols), figsize=(4 * len(cols), 7), squeeze=False)
    names = [n for n, _ in ABLATIONS]
    for row, metric in enumerate(("rmse_deg", "mae_deg")):
        for c, col in enumerate(cols):
            ax = axes[row][c]
            if col == "overall":
                cats = ["all"]
                vals = [[results["models"][n][metric]] for n in names]
            else:
                cats = list(results["models"][names[0]]["breakdown"][col])
                vals = [[results["models"][n]["breakdown"][col][k][metric] for k in cats] for n in names]
            x = np.arange(len(cats))
            w = 0.8 / len(names)
            for i, n in enumerate(names):
                ax.bar(x + i * w - 0.4 + w / 2, vals[i], w, label=n)
            ax.set_xticks(x, cats, rotation=30, fontsize=8)
            ax.set_title(f"{metric.split('_')[0].upper()} by {col}", fontsize=10)
            ax.set_ylabel("degrees")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def time_dnn(model: Any, data: Any, n: int = 200) -> float:
    """Median single-frame DNN inference time in ms."""
    ts = []
    for i in range(n):
        j = i % len(data)
        t = time.perf_counter()
        model.predict(
            data.angles[j : j + 1],
            data.masks[j : j + 1].astype(np.float32) / 255.0,
            data.descriptor[j : j + 1],
        )
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1000.0)


def time_mediapipe(
    paths: list[Path], test_recordings: set[str], model_path: Path, args: argparse.Namespace
) -> dict[str, Any]:
    """Stage latencies of the full pipeline with mediapipe keypoints on test frames.

    Frames are tried evenly over the test recordings until ``--rt-frames`` of them ran the whole pipeline
    (mediapipe found the person, not filtered) or ten times that many were tried; medians are over the
    frames that ran the whole pipeline (a frame where mediapipe finds nobody stops after the keypoints).
    """
    from app.recording.reader import Recording
    from pipelines.occlusion_pose.runner import PosePipeline

    cfg = pipeline_config(args, keypoints="mediapipe")
    pipe = PosePipeline(cfg, model_path=model_path)
    lat: list[dict[str, float]] = []
    cpu_s: list[float] = []
    sizes: set[tuple[int, int]] = set()
    tried = found = 0
    test_paths = [p for p in paths if p.stem in test_recordings]
    per_rec = max(1, (10 * args.rt_frames) // max(1, len(test_paths)))
    for p in test_paths:
        with Recording.open(p) as rec:
            for i in np.linspace(0, len(rec) - 1, min(per_rec, len(rec))).astype(int):
                frame = rec.frame(int(i))
                if frame.color is not None:
                    sizes.add((frame.color.shape[1], frame.color.shape[0]))
                c0 = time.process_time()
                r = pipe.step(frame)
                c1 = time.process_time() - c0  # all threads of this process: robust to a busy machine
                tried += 1
                found += r.keypoints_raw is not None
                if not r.filtered:
                    lat.append(r.latency_ms)
                    cpu_s.append(c1)
                if len(lat) >= args.rt_frames:
                    break
        if len(lat) >= args.rt_frames:
            break
    med = {k: float(np.median([d.get(k, 0.0) for d in lat])) for k in lat[0]} if lat else {}
    rt = {br: float(np.median([sum(d.get(s, 0.0) for s in st) for d in lat]) / 1000.0) if lat else float("nan")
          for br, st in RT_STAGES.items()}  # fmt: skip
    return {"frames": len(lat), "tried": tried, "image_sizes": sorted(sizes), "keypoints_found": found,
            "stage_ms_median": med, "rt_s_median": rt, "total_s_median": med.get("total", float("nan")) / 1000.0,
            "cpu_s_median": float(np.median(cpu_s)) if cpu_s else float("nan")}  # fmt: skip


def corsmal_report(path: Path, model_path: Path, args: argparse.Namespace) -> dict[str, Any]:
    """The full pipeline with mediapipe on the real clip (resized to 640 px wide, no camera model)."""
    import cv2

    from pipelines.common.types import Frame
    from pipelines.occlusion_pose.runner import PosePipeline

    if not path.is_file():
        return {"skipped": f"{path} not found"}
    pipe = PosePipeline(pipeline_config(args, keypoints="mediapipe"), model_path=model_path)
    cap = cv2.VideoCapture(str(path))
    rows = []
    i = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        h, w = bgr.shape[:2]
        bgr = cv2.resize(bgr, (640, round(h * 640 / w)), interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        r = pipe.step(Frame(index=i, t_ns=int(i * 1e9 / 30), color=rgb))
        # the red cup, for a rough check that the mask is on the object (hue near 0, saturated)
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        red = ((hsv[..., 0] < 8) | (hsv[..., 0] > 170)) & (hsv[..., 1] > 120) & (hsv[..., 2] > 60)
        on_cup = r.mask is not None and red.sum() > 0 and (r.mask & red).sum() > 0.5 * red.sum()
        rows.append(
            (r.keypoints_raw is not None, not r.filtered, r.mask is not None, on_cup, r.latency_ms["total"])
        )
        i += 1
    cap.release()
    a = np.array(rows, dtype=float).reshape(-1, 5)
    hand = a[56:] if len(a) > 56 else a[:0]
    return {"clip": str(path), "frames": len(a), "keypoints_found": int(a[:, 0].sum()),
            "not_filtered": int(a[:, 1].sum()), "mask_found": int(a[:, 2].sum()),
            "mask_on_red_cup": int(a[:, 3].sum()), "handover_frames": len(hand),
            "mask_on_red_cup_handover": int(hand[:, 3].sum()) if len(hand) else 0,
            "rt_s_median": float(np.median(a[:, 4]) / 1000.0) if len(a) else None}  # fmt: skip


def ensure_grid(grid: Path, *, participants: int, seed: int, config: GridConfig | None = None) -> bool:
    """Generate the grid into ``grid`` unless it already holds recordings; whether it generated.

    A grid this bench generates is its own cache, tagged so that the dashboard's list leaves its
    participants out (they still open by path); a grid made with ``generate grid`` is left as it is."""
    if grid.is_dir() and any(grid.rglob("*.mcap")):
        return False
    from app.generate.scenes.grid import generate_grid

    mark_cache_dir(grid, "handover-studio bench-pose")
    print(f"generating the grid ({participants} participants, seed {seed}) in {grid} ...")
    t = time.perf_counter()
    generate_grid(grid, participants=participants, seed=seed, config=config)
    print(f"  generated in {time.perf_counter() - t:.0f} s")
    return True


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from app.eval.pose_features import DEFAULT_CACHE, expand_recordings, extract_features
    from pipelines.occlusion_pose.train import joint_errors_deg, predict, train_model

    grid = Path(args.grid)
    ensure_grid(grid, participants=args.participants, seed=args.seed)
    paths = expand_recordings([str(grid)])
    config = pipeline_config(args)
    cache = Path(args.cache) if args.cache else DEFAULT_CACHE
    t0 = time.perf_counter()
    with tqdm(desc=f"features ({config.keypoints} keypoints)", unit="frame") as bar:
        data = extract_features(
            paths, config, cache_dir=cache, progress=bar.update, engine=engine_from_args(args)
        )
    t_feat = time.perf_counter() - t0
    is_train, train_p, test_p = split_by_participant(data.attrs["participant"], args.train_participants)
    usable = data.usable()
    train, test = data.subset(is_train), data.subset(~is_train & usable)
    results: dict[str, Any] = {
        "grid": str(grid), "recordings": len(paths), "frames": len(data), "keypoints": config.keypoints,
        "train_participants": train_p, "test_participants": test_p,
        "train_frames": int(train.usable().sum()), "test_frames": len(test),
        "filtered_frames": {"train": int(train.filtered.sum()), "test": int((~is_train & data.filtered).sum())},
        "mask_found_share": float(data.mask_found[usable].mean()) if usable.any() else 0.0,
        "feature_extraction_s": t_feat, "models": {},
    }  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tc = train_config(args)
    results["train_config"] = asdict(tc)
    if args.cv_folds:
        return run_cv(train, tc, args.cv_folds, out, results)
    full_model = None
    for name, branches in ABLATIONS:
        t = time.perf_counter()
        with tqdm(total=args.epochs, desc=f"train {name}", unit="epoch", leave=False) as bar:
            model, hist = train_model(train, branches, tc, progress=lambda e, l: bar.update(1))  # noqa: E741
        t_train = time.perf_counter() - t
        pred = predict(model, test)
        res = {**joint_errors_deg(pred, test.target), "branches": branches, "train_s": t_train,
               "final_mse": hist[-1], "dnn_ms": time_dnn(model, test),
               "breakdown": {b: breakdown(pred, test.target, test.attrs[b]) for b in BREAKDOWNS if b in test.attrs}}  # fmt: skip
        results["models"][name] = res
        model.save(out / f"model_{branches.replace(',', '_')}.pt",
                   extra={"train_participants": train_p, "train_config": asdict(tc)})  # fmt: skip
        if branches == "angles,mask,descriptor":
            full_model = out / "model_angles_mask_descriptor.pt"
        print(f"{name:22s} MAE {res['mae_deg']:6.2f}  RMSE {res['rmse_deg']:6.2f}  train {t_train:5.0f} s")
    assert full_model is not None
    if args.save_default:
        Path(args.save_default).parent.mkdir(parents=True, exist_ok=True)
        Path(args.save_default).write_bytes(full_model.read_bytes())
    test_recs = set(np.unique(test.recording).tolist())
    if args.rt_frames > 0:
        results["rt_mediapipe"] = time_mediapipe(paths, test_recs, full_model, args)
    results["corsmal"] = corsmal_report(Path(args.corsmal), full_model, args)
    pose_only, full = results["models"]["Pose Only"], results["models"]["Multimodal (full)"]
    results["gain_vs_pose_only_pct"] = 100.0 * (pose_only["mae_deg"] - full["mae_deg"]) / pose_only["mae_deg"]
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
    plot_fig3(out / "fig3.png", results)
    table = format_tables(results)
    (out / "tables.md").write_text(table)
    print(table)
    print(f"written: {out / 'results.json'}, {out / 'tables.md'}, {out / 'fig3.png'}")
    return 0


def run_cv(train: Any, tc: Any, n_folds: int, out: Path, results: dict[str, Any]) -> int:
    """``--cv-folds``: the four models cross-validated over the training participants only."""
    from tqdm import tqdm

    from pipelines.occlusion_pose.train import cross_validate

    cv: dict[str, Any] = {
        "train_participants": results["train_participants"], "folds": n_folds,
        "train_config": results["train_config"], "models": {},
    }  # fmt: skip
    for name, branches in ABLATIONS:
        t = time.perf_counter()
        with tqdm(total=n_folds * tc.epochs, desc=f"cv {name}", unit="epoch", leave=False) as bar:
            r = cross_validate(train, branches, tc, n_folds, progress=lambda f, e, l: bar.update(1))  # noqa: E741
        cv["models"][name] = {**r, "branches": branches, "time_s": time.perf_counter() - t}
        print(f"{name:22s} CV MAE {r['mae_deg']:6.2f}  RMSE {r['rmse_deg']:6.2f}  "
              f"folds {' '.join(f'{m:.2f}' for m in r['fold_mae_deg'])}")  # fmt: skip
    po, full = cv["models"]["Pose Only"]["mae_deg"], cv["models"]["Multimodal (full)"]["mae_deg"]
    cv["gain_vs_pose_only_pct"] = 100.0 * (po - full) / po
    (out / "cv.json").write_text(json.dumps(cv, indent=2, default=str) + "\n")
    table = format_cv(cv)
    (out / "cv.md").write_text(table)
    print(table)
    print(f"written: {out / 'cv.json'}, {out / 'cv.md'}")
    return 0


def format_cv(cv: dict[str, Any]) -> str:
    folds = cv["models"][ABLATIONS[0][0]]["folds"]
    lines = [f"{cv['folds']}-fold CV over the training participants ({cv['train_config']})", "",
             "| Model | MAE | RMSE | " + " | ".join("held out " + ",".join(f) for f in folds) + " |",
             "|---|---|---|" + "---|" * len(folds)]  # fmt: skip
    for name, _ in ABLATIONS:
        m = cv["models"][name]
        lines.append(f"| {name} | {m['mae_deg']:.2f} | {m['rmse_deg']:.2f} | "
                     + " | ".join(f"{x:.2f}" for x in m["fold_mae_deg"]) + " |")  # fmt: skip
    lines += [
        "",
        f"CV MAE gain of the full model over pose only: {cv['gain_vs_pose_only_pct']:.1f}% (paper: 17.7%)",
    ]
    return "\n".join(lines) + "\n"


def format_tables(results: dict[str, Any]) -> str:
    rt = results.get("rt_mediapipe", {}).get("rt_s_median", {})
    lines = ["Table I: MAE / RMSE (degrees) on the test participants, RT (s, median, mediapipe keypoints)", "",
             "| Model | MAE | RMSE | RT (s) | DNN (ms) | train (s) |", "|---|---|---|---|---|---|"]  # fmt: skip
    for name, branches in ABLATIONS:
        m = results["models"][name]
        r = rt.get(branches, float("nan"))
        lines.append(
            f"| {name} | {m['mae_deg']:.2f} | {m['rmse_deg']:.2f} | {r:.3f} | {m['dnn_ms']:.2f} | {m['train_s']:.0f} |"
        )
    lines += [
        "",
        f"MAE gain of the full model over pose only: {results['gain_vs_pose_only_pct']:.1f}% (paper: 17.7%)",
    ]
    rtm = results.get("rt_mediapipe")
    if rtm:
        lines += [
            "",
            f"Full pipeline with mediapipe: it found the person in {rtm['keypoints_found']}/{rtm.get('tried', '?')} "
            f"test frames tried; over {rtm['frames']} full runs {rtm['image_sizes']}: wall "
            f"{rtm['total_s_median']:.3f} s median, CPU {rtm['cpu_s_median']:.3f} s median; stages (ms): "
            + ", ".join(f"{k} {v:.1f}" for k, v in rtm["stage_ms_median"].items()),
        ]
    lines.append("")
    for b in BREAKDOWNS:
        first = results["models"][ABLATIONS[0][0]]["breakdown"].get(b)
        if not first:
            continue
        cats = list(first)
        lines += [f"Fig. 3 by {b}: MAE / RMSE (degrees)", "", "| Model | " + " | ".join(cats) + " |",
                  "|---|" + "---|" * len(cats)]  # fmt: skip
        for name, _ in ABLATIONS:
            bd = results["models"][name]["breakdown"][b]
            lines.append(
                f"| {name} | "
                + " | ".join(f"{bd[c]['mae_deg']:.2f} / {bd[c]['rmse_deg']:.2f}" for c in cats)
                + " |"
            )
        lines.append("")
    c = results.get("corsmal", {})
    if "frames" in c:
        lines += [f"CORSMAL {Path(c['clip']).name}: keypoints in {c['keypoints_found']}/{c['frames']} frames, "
                  f"object mask in {c['mask_found']}/{c['frames']}, mask on the red cup in "
                  f"{c['mask_on_red_cup_handover']}/{c['handover_frames']} handover frames (56+), "
                  f"RT median {c['rt_s_median']:.3f} s", ""]  # fmt: skip
    return "\n".join(lines) + "\n"
