"""Paired tests between methods on the same trials (same scene seeds, same latency draws).

McNemar's exact test on success (the discordant pairs b, c are binomial(b + c, 1/2) under the
null) and Wilcoxon's signed-rank test on trial time (scipy, if installed). Pairing removes the
scene-to-scene luck that unpaired comparisons (the report's) have to carry.
"""

from __future__ import annotations

import math
from itertools import combinations


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p-value from the discordant counts (b: only A won, c: only B)."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def wilcoxon_p(x: list[float], y: list[float]) -> float | None:
    """Two-sided Wilcoxon signed-rank p-value of paired samples; None without scipy or data."""
    try:
        from scipy.stats import wilcoxon
    except ImportError:
        return None
    diffs = [a - b for a, b in zip(x, y, strict=True)]
    if len(diffs) < 2 or all(abs(d) < 1e-12 for d in diffs):
        return 1.0 if diffs else None
    return float(wilcoxon(x, y, zero_method="wilcox").pvalue)


def paired_tests(records: list[dict], methods: list[str], alpha: float = 0.05) -> list[dict]:
    """Every pair of methods over the (condition, trial) keys both have."""
    by = {(r["method"], r["condition"], r["trial"]): r for r in records}
    keys = sorted({(r["condition"], r["trial"]) for r in records})
    out = []
    for a, b in combinations(methods, 2):
        common = [k for k in keys if (a, *k) in by and (b, *k) in by]
        ra = [by[(a, *k)] for k in common]
        rb = [by[(b, *k)] for k in common]
        only_a = sum(1 for x, y in zip(ra, rb, strict=True) if x["success"] and not y["success"])
        only_b = sum(1 for x, y in zip(ra, rb, strict=True) if y["success"] and not x["success"])
        p_succ = mcnemar_exact(only_a, only_b)
        ta = [x["elapsed_s"] for x in ra]
        tb = [y["elapsed_s"] for y in rb]
        p_time = wilcoxon_p(ta, tb) if common else None
        out.append(
            {
                "a": a,
                "b": b,
                "n": len(common),
                "only_a": only_a,
                "only_b": only_b,
                "p_success": p_succ,
                "success_differs": p_succ < alpha,
                "mean_time_diff_s": (sum(ta) - sum(tb)) / len(common) if common else None,
                "p_time": p_time,
                "time_differs": None if p_time is None else p_time < alpha,
            }
        )
    return out
