"""The report's own numbers (real robot, garment folding, 30 trials per method), for report.md.

Tables 3 and 4 of the report (`../shared/paper/real-time-vla-report.tex`, sec. 6.1.3) and its
two-stage timing table. Keys are the method names an eval config's `paper:` field uses.
"""

from __future__ import annotations

PAPER_LABEL = "report (real robot, garment folding)"
SIM_LABEL = "rtvla (sim)"  # the run's conditions (tasks) are named in the report's header

# method: inference Hz, publication Hz, NFE, successes, N, Wilson % [lo, hi], mean time s,
# throughput /h, max |accel| left_j3 rad/s^2, Tail Gap rad, Switch Gap rad
PAPER = {
    "vlash": dict(
        name="VLASH", inf_hz=2, pub_hz=30, nfe=10, s=28, n=30, wilson=(78.7, 98.2),
        time_s=77.73, q=43.22, max_acc=73.9, tail=0.0459, switch=0.0173,
    ),
    "training_time_rtc": dict(
        name="Training-time RTC", inf_hz=1, pub_hz=30, nfe=10, s=19, n=30, wilson=(45.5, 78.1),
        time_s=129.37, q=17.62, max_acc=392.8, tail=0.1201, switch=0.0630,
    ),
    "legato": dict(
        name="Legato", inf_hz=2, pub_hz=50, nfe=5, s=29, n=30, wilson=(83.3, 99.4),
        time_s=73.56, q=47.31, max_acc=46.6, tail=0.0193, switch=0.0062,
    ),
    "temporal_smoothing": dict(
        name="Temporal Smoothing", inf_hz=3, pub_hz=30, nfe=10, s=23, n=30, wilson=(59.1, 88.2),
        time_s=93.93, q=29.38, max_acc=25.6, tail=0.0967, switch=0.0998,
    ),
    "naive_async": dict(
        name="Naive Asynchronous", inf_hz=1, pub_hz=30, nfe=10, s=19, n=30, wilson=(45.5, 78.1),
        time_s=124.13, q=18.37, max_acc=744.1, tail=0.1799, switch=0.1538,
    ),
    "rtc": dict(
        name="Inference-time RTC", inf_hz=3, pub_hz=30, nfe=10, s=18, n=30, wilson=(42.3, 75.4),
        time_s=133.73, q=16.15, max_acc=65.55, tail=0.1310, switch=0.1164,
    ),
}  # fmt: skip

# The report's inference times (ms) by NFE (its Table 1 and two-stage table), and speedups
# against 10 NFE.
PAPER_INFERENCE_MS = {10: 61.557, 5: 36.808, 2: 21.956}
PAPER_SPEEDUP = {10: 1.0, 5: 61.557 / 36.808, 2: 2.804}
