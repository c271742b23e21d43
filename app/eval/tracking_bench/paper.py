"""The fast-perception paper's results as published: Table 1 (against other trackers), Table 2 (the
ablation) and the per-frame latencies, printed beside the same tables measured here.

Cells are (IoU %, min IoU %, P %, nCLE).
"""

from __future__ import annotations

PAPER_TABLE1 = {
    "simple": {"Yolov7-f": (71.17, 24.70, 91.13, 0.75), "THOR": (63.69, 17.80, 82.15, 0.78),
               "STARK": (71.22, 31.04, 90.41, 0.84), "ours": (71.93, 34.15, 92.37, 0.67)},
    "fast": {"Yolov7-f": (65.50, 25.21, 85.89, 0.78), "THOR": (59.28, 8.40, 69.32, 0.82),
             "STARK": (65.78, 0.0, 86.46, 0.98), "ours": (66.79, 25.82, 86.79, 0.69)},
    "occlusion": {"Yolov7-f": (52.76, 0.0, 53.60, 0.88), "THOR": (47.92, 0.0, 31.82, 0.83),
                  "STARK": (55.51, 0.0, 60.21, 0.80), "ours": (58.22, 10.97, 65.17, 0.78)},
    "adversarial": {"Yolov7-f": (65.24, 14.96, 70.23, 0.83), "THOR": (55.20, 15.91, 63.22, 0.82),
                    "STARK": (54.98, 2.52, 62.75, 0.96), "ours": (66.54, 31.19, 73.60, 0.68)},
}  # fmt: skip
PAPER_TABLE2 = {
    "simple": {"THOR-f": (63.42, 18.13, 76.25, 0.74), "THOR-fo": (65.69, 23.98, 85.85, 0.74),
               "THOR-fod (ours)": (70.51, 30.48, 92.89, 0.66), "compensated": (64.70, 16.79, 77.76, 0.77),
               "simple": (60.27, 15.20, 68.33, 0.79)},
    "fast": {"THOR-f": (59.39, 10.62, 84.02, 0.67), "THOR-fo": (61.88, 17.96, 86.70, 0.66),
             "THOR-fod (ours)": (66.79, 25.82, 86.79, 0.69), "compensated": (60.30, 14.79, 73.80, 0.73),
             "simple": (51.04, 9.97, 52.83, 0.79)},
    "occlusion": {"THOR-f": (48.26, 0.00, 42.39, 0.83), "THOR-fo": (52.68, 9.12, 52.79, 0.79),
                  "THOR-fod (ours)": (58.22, 10.97, 65.17, 0.78), "compensated": (54.92, 0.0, 55.90, 0.80),
                  "simple": (48.31, 0.0, 48.30, 0.86)},
    "adversarial": {"THOR-f": (55.33, 18.56, 57.42, 0.76), "THOR-fo": (60.55, 27.31, 67.61, 0.72),
                    "THOR-fod (ours)": (66.54, 31.19, 73.60, 0.68), "compensated": (59.61, 10.64, 69.40, 0.76),
                    "simple": (48.53, 2.75, 45.86, 0.97)},
}  # fmt: skip
PAPER_LATENCY_S = {"THOR": 0.1036, "Yolov7-f": 0.0352, "STARK": 0.0333, "ours": 0.0183}
"""Per-frame latency on a Jetson Xavier, seconds."""
