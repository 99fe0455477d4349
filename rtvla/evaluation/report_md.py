"""report.md of an eval: the report's tables with its numbers beside rtvla's, and verdicts."""

from __future__ import annotations

from typing import Any

from rtvla.evaluation.paper import PAPER, PAPER_INFERENCE_MS, PAPER_LABEL, SIM_LABEL


def _f(v: Any, fmt: str = ".3f", none: str = "undefined") -> str:
    return none if v is None else format(v, fmt)


def _pct(lo: float, hi: float) -> str:
    return f"[{100 * lo:.1f}, {100 * hi:.1f}]"


def task_table(res: dict) -> list[str]:
    lines = [
        "## Task results (the report's Table 3)",
        "",
        "Publication Hz with (xS): chunks replayed at S times the policy's speed "
        "(`resample.time_scale`). Mean time over all trials (failures count with their time "
        "limit); throughput = rate * 3600 / mean time.",
        "",
        "| source | method | inference Hz | publication Hz | NFE | success | 95% Wilson | "
        "mean time s | throughput /h |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["methods"]:
        rates = m["rates"]
        scale = m.get("time_scale")
        pub = f"{rates.get('publish_hz', '-')}" + (
            f" (x{scale:g})" if scale not in (None, 1) else ""
        )
        lines.append(
            f"| {SIM_LABEL} | {m['label']} | {rates.get('inference_hz') or 'back-to-back'} | "
            f"{pub} | {m['nfe'] or '-'} | "
            f"{m['successes']}/{m['n']} ({100 * (m['rate'] or 0):.1f}%) | "
            f"{_pct(*m['wilson'])} | {_f(m['mean_time_s'], '.2f', '-')} | "
            f"{_f(m['throughput_per_h'], '.1f', '-')} |"
        )
    for key, p in PAPER.items():
        lines.append(
            f"| {PAPER_LABEL} | {p['name']} ({key}) | {p['inf_hz']} | {p['pub_hz']} | {p['nfe']} | "
            f"{p['s']}/{p['n']} ({100 * p['s'] / p['n']:.1f}%) | [{p['wilson'][0]}, "
            f"{p['wilson'][1]}] | {p['time_s']} | {p['q']} |"
        )
    return lines


def condition_table(res: dict) -> list[str]:
    conds = res["conditions"]
    lines = [
        "## Per method and condition (the report's Table S1; rtvla only)",
        "",
        "| method | " + " | ".join(conds) + " |",
        "|---|" + "---|" * len(conds),
    ]
    for m in res["methods"]:
        cells = []
        for c in conds:
            b = m["by_condition"][c]
            cells.append(
                f"{b['successes']}/{b['n']} {_pct(*b['wilson'])}, "
                f"{_f(b['mean_time_s'], '.2f', '-')} s"
            )
        lines.append(f"| {m['label']} | " + " | ".join(cells) + " |")
    return lines


def _gap_cells(g: dict) -> str:
    acc = g["max_acc"]
    return (
        f"{_f(acc['median_trial'], '.1f', '-')} ({_f(acc['worst_trial'], '.1f', '-')}) | "
        f"{_f(g['tail_gap'], '.4f')} | {_f(g['switch_gap'], '.4f')} | {g['n_omega']} | {g['n_b']}"
    )


def continuity_table(res: dict) -> list[str]:
    joint = res["joint"]
    lines = [
        f"## Action continuity (the report's Table 4): `{joint}` and the mean over arm joints",
        "",
        "Max |acceleration| is the median trial's (worst trial in brackets), rad/s^2; gaps in "
        "rad, pooled over all trials' overlap ticks; n(Omega) and n(B) are those tick counts. "
        "An empty set is undefined, never 0.",
        "",
        f"| source | method | {joint} max acc | Tail Gap | Switch Gap | n(Omega) | n(B) | "
        "arms max acc | arms Tail Gap | arms Switch Gap |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in res["methods"]:
        c = m["continuity"]
        if not c:
            continue
        a = c["arm_mean"]
        lines.append(
            f"| {SIM_LABEL} | {m['label']} | {_gap_cells(c['report_joint'])} | "
            f"{_f(a['max_acc']['median_trial'], '.1f', '-')} | {_f(a['tail_gap'], '.4f')} | "
            f"{_f(a['switch_gap'], '.4f')} |"
        )
    for key, p in PAPER.items():
        lines.append(
            f"| {PAPER_LABEL} | {p['name']} ({key}) | {p['max_acc']} | {p['tail']} | "
            f"{p['switch']} | - | - | - | - | - |"
        )
    return lines


def timing_table(res: dict) -> list[str]:
    lines = [
        "## Inference time and speedup against the 10-NFE baseline (the report's Tables 5, 7)",
        "",
        f"Baseline: `{res['baseline']}`. T_model is the model time each request took in the "
        "run (in virtual time: the configured latency model), round trip includes the queue.",
        "",
        "| method | NFE | T_model ms | speedup | round trip ms | realized delay ticks | "
        "requests/trial | report ms (same NFE) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for m in res["methods"]:
        t = m["timing"]
        lines.append(
            f"| {m['label']} | {m['nfe'] or '-'} | {_f(t['T_model_ms'], '.2f', '-')} | "
            f"{_f(t['speedup_vs_baseline'], '.3f', '-')}x | {_f(t['T_roundtrip_ms'], '.2f', '-')} "
            f"| {_f(t['delay_realized_ticks'], '.2f', '-')} | "
            f"{_f(t['requests_per_trial'], '.1f', '-')} | "
            f"{PAPER_INFERENCE_MS.get(m['nfe'], '-')} |"
        )
    return lines


def paired_table(res: dict) -> list[str]:
    lines = [
        "## Paired comparisons (same scenes, same latency draws)",
        "",
        "McNemar exact test on success (only A / only B succeeded), Wilcoxon signed-rank on "
        "trial time; 'real' = p < 0.05.",
        "",
        "| A | B | n | only A | only B | p success | mean time A-B s | p time | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for p in res["paired"]:
        verdict = []
        if p["success_differs"]:
            verdict.append("success differs")
        if p["time_differs"]:
            verdict.append("time differs")
        lines.append(
            f"| {p['a']} | {p['b']} | {p['n']} | {p['only_a']} | {p['only_b']} | "
            f"{p['p_success']:.3g} | {_f(p['mean_time_diff_s'], '+.2f', '-')} | "
            f"{_f(p['p_time'], '.3g', '-')} | {', '.join(verdict) or 'not distinguishable'} |"
        )
    return lines


def _by_paper(res: dict) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for m in res["methods"]:
        if m.get("paper"):
            out.setdefault(m["paper"], []).append(m)
    return out


def _metric(m: dict, what: str) -> float | None:
    c = m["continuity"].get("report_joint") if m["continuity"] else None
    if c is None:
        return None
    if what == "max_acc":
        return c["max_acc"]["median_trial"]
    if what == "max_acc_worst":
        return c["max_acc"]["worst_trial"]
    return c[what]


def _extreme(rows: list[dict], target: dict, what: str, highest: bool) -> tuple[bool | None, str]:
    vals = {m["label"]: _metric(m, what) for m in rows}
    if vals[target["label"]] is None:
        return None, f"{target['label']}'s value is undefined"
    known = {k: v for k, v in vals.items() if v is not None}
    best = max(known, key=known.get) if highest else min(known, key=known.get)
    word = "highest" if highest else "lowest"
    return best == target["label"], f"{word} is {best} ({known[best]:.4g})"


def orderings(res: dict) -> list[str]:
    """The report's four orderings, each confirmed or not by this run.

    Each report method is represented by its first row (`paper` field); a second reading of
    the same method (Legato's two) is checked in the Legato orderings only, in its place.
    """
    paper = _by_paper(res)
    primary = [rows[0] for rows in paper.values()]
    lines = [
        "## The report's orderings in the sim",
        "",
        "Among the methods that stand for the report's six (config field `paper`), for "
        f"`{res['joint']}`. Accelerations are compared only among methods at the same "
        "publication rate: finite differences scale with 1/h^2 (the report compares Legato at "
        "50 Hz with the rest at 30 Hz).",
        "",
    ]

    def verdict(ok: bool | None) -> str:
        return {True: "confirmed", False: "not confirmed", None: "cannot tell"}[ok]

    def pool_with(m: dict) -> list[dict]:
        return [m if x["paper"] == m["paper"] else x for x in primary]

    def same_rate(m: dict) -> list[dict]:
        hz = m["rates"].get("publish_hz")
        return [x for x in primary if x["rates"].get("publish_hz") == hz]

    checks = []
    for key, text, highest in (
        ("naive_async", "naive async has the worst max acceleration", True),
        ("temporal_smoothing", "temporal smoothing has the lowest max acceleration", False),
    ):
        for m in paper.get(key, [])[:1]:
            hz = m["rates"].get("publish_hz")
            for what, which in (("max_acc", "median trial"), ("max_acc_worst", "worst trial")):
                label = f"{text} ({which}, among the methods publishing at {hz} Hz)"
                checks.append((label, m, same_rate(m), what, highest))
    for m in paper.get("legato", []):
        pool = pool_with(m)
        checks.append(
            (f"Legato ({m['label']}) has the lowest Tail Gap", m, pool, "tail_gap", False)
        )
        checks.append(
            (f"Legato ({m['label']}) has the lowest Switch Gap", m, pool, "switch_gap", False)
        )
    for text, m, pool, what, highest in checks:
        ok, why = _extreme(pool, m, what, highest)
        lines.append(f"- {text}: **{verdict(ok)}** ({why}).")
    if paper.get("legato") and paper.get("vlash"):
        for leg in paper["legato"]:
            pool = pool_with(leg)
            ranked = sorted(pool, key=lambda x: -(x["rate"] or 0))
            cut = ranked[1]["rate"] or 0
            ok = all((x["rate"] or 0) >= cut for x in (leg, paper["vlash"][0]))
            rates = ", ".join(f"{x['label']} {x['successes']}/{x['n']}" for x in ranked)
            lines.append(
                f"- Legato ({leg['label']}) and VLASH have the highest success: "
                f"**{verdict(ok)}** (ranked: {rates})."
            )
    else:
        lines.append("- Legato and VLASH have the highest success: cannot tell (not in this run).")
    return lines


def render(res: dict, info: dict, notes: list[str] | None = None) -> str:
    head = [
        f"# Evaluation `{res['name']}`",
        "",
        f"{len(res['methods'])} methods x {len(res['conditions'])} conditions "
        f"({', '.join(res['conditions'])}) x {res['trials_per_condition']} trials, paired seeds. "
        f"Wall time {info.get('wall_s', 0):.0f} s ({info.get('ran', 0)} trials run, "
        f"{info.get('reused', 0)} reused) on backend {info.get('backend')} with "
        f"{info.get('workers')} workers. Code revision {info.get('code_revision') or 'unknown'}"
        + (
            f"; reused trials ran on {', '.join(info['reused_revisions'])}."
            if info.get("reused_revisions")
            else "."
        ),
        "",
        f"Sources: '{PAPER_LABEL}' are the report's numbers; '{SIM_LABEL}' are this run's.",
        "",
    ]
    body = []
    for part in (
        task_table,
        condition_table,
        continuity_table,
        timing_table,
        paired_table,
        orderings,
    ):
        body += [*part(res), ""]
    tail = []
    if notes:
        tail = ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return "\n".join(head + body + tail)
