"""The two-stage 2-NFE sampler where its premise can hold: multimodal demonstrations (issue 14).

Collects multimodal scripted-expert insertion demonstrations (which arm moves first, drawn per
episode; configs/collect_multimodal_insertion.yaml, state + object poses, no cameras), trains
two models on the same episodes with the same seed, steps and optimizer from
configs/train_multimodal_insertion.yaml, one with the report's two-stage objective and one with
plain flow matching, and evaluates each with `rtvla offline`'s evaluator on the held-out
episodes: integration error against the model's own Euler-100 solution from the same noise
(Euler-200 as a check, the two-stage grid with the plain local velocity as the shortcut's
ablation), mode coverage and the energy distance between each sampler's draws and the
demonstrations at the nearest states. It prints the issue's ratios:

    two-stage integration error / Euler-2's          <= 0.5
    two-stage mode coverage vs Euler-10's            within 10%, Euler-2's measurably short

the shortcut term's share of the two-stage loss over training (lambda x shortcut loss /
(first-stage loss + lambda x shortcut loss), per quarter of the run), and the velocity field
(r_k, theta_k of 10-NFE Euler) of each multimodal model beside the shipped unimodal
transfer-cube checkpoint's (--unimodal-checkpoint/--unimodal-dataset; skipped without them).
Mode coverage and the energy distance are measured twice: on evenly spaced frames, and on the
first --start-frames frames of every held-out episode, where both arms are still at rest and
the state does not yet tell which arm goes first (later, the moving arm shows the mode: the
model follows it). --reuse-reports prints the saved reports instead of evaluating again.

    python benchmarks/two_stage_multimodal.py --episodes 40 --steps 1000      # ~10 min, 2 cores
    python benchmarks/two_stage_multimodal.py --finetune-steps 1000   # + fine-tuned from FM
    python benchmarks/two_stage_multimodal.py --episodes 60 --val-episodes 8 --steps 5000 \
        --finetune-steps 2500 --out runs/two_stage_multimodal_long      # the saved run

Everything lands in --out; a rerun with the same arguments reuses the dataset and checkpoints.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch
import yaml

from rtvla.evaluation.config import OfflineConfig
from rtvla.evaluation.offline import OfflineEvaluator, format_table, json_safe
from rtvla.evaluation.velocity_field import format_side_by_side
from rtvla.training.config import TrainConfig
from rtvla.training.trainer import Trainer

COLLECT = "configs/collect_multimodal_insertion.yaml"
TRAIN = "configs/train_multimodal_insertion.yaml"
OFFLINE = "configs/offline_multimodal_insertion.yaml"
UNIMODAL_OFFLINE = "configs/offline_transfer_cube.yaml"
TARGET_IE = 0.5
TARGET_COVERAGE = 0.10


def collect(root: Path, episodes: int, seed: int) -> Path:
    from rtvla.cli.main import main as cli_main
    from rtvla.datasets import LeRobotDataset

    if (root / "meta" / "info.json").exists():
        ds = LeRobotDataset(root)
        if ds.num_episodes == episodes:
            print(f"dataset: reusing {root} ({ds.num_episodes} episodes)")
            return root
        raise SystemExit(f"{root} holds {ds.num_episodes} episodes, not {episodes}: remove it")
    start = time.perf_counter()
    args = ["collect", COLLECT, "--episodes", str(episodes), "--out", str(root)]
    if cli_main([*args, "--seed", str(seed), "--no-progress"]) != 0:
        raise SystemExit("collection failed")
    print(f"dataset: {episodes} episodes in {time.perf_counter() - start:.0f} s -> {root}")
    return root


def train(
    args: argparse.Namespace,
    dataset: Path,
    name: str,
    objective: str,
    steps: int,
    init_from: Path | None = None,
) -> Path:
    out = args.out / name
    if (out / "model.pt").exists():
        print(f"{name}: reusing {out / 'model.pt'}")
        return out / "model.pt"
    raw = yaml.safe_load(Path(TRAIN).read_text())
    raw.update(out_dir=str(out), steps=steps, seed=args.seed, progress=False)
    raw["dataset"].update(root=str(dataset), val_episodes=args.val_episodes)
    raw["objective"]["name"] = objective
    if objective == "flow_matching":
        raw["objective"]["params"] = {}
    raw["validation"]["every"] = steps
    raw["checkpoint_every"] = steps
    if init_from is not None:
        raw["init_from"] = str(init_from)
        raw["optimizer"].update(lr=1e-4, end_lr=1e-5, warmup_steps=50)
    start = time.perf_counter()
    result = Trainer(TrainConfig.model_validate(raw)).run()
    wall = time.perf_counter() - start
    print(f"{name}: {objective}, {steps} steps in {wall:.0f} s ({steps / wall:.1f} steps/s)")
    return Path(result.checkpoint)


def shortcut_share(run_dir: Path, weight: float = 0.1) -> list[dict[str, float]]:
    """Per quarter of the run's logged two-stage steps: lambda x shortcut / (first stage +
    lambda x shortcut), and the two losses' means."""
    rows = []
    for line in (run_dir / "metrics.jsonl").read_text().splitlines():
        r = json.loads(line)
        if "loss_shortcut" in r and "loss_first_stage" in r:
            rows.append((r["step"], r["loss_first_stage"], r["loss_shortcut"]))
    quarters = [rows[i * len(rows) // 4 : (i + 1) * len(rows) // 4] for i in range(4)]
    return [
        {
            "steps": f"{q[0][0]}-{q[-1][0]}",
            "share": sum(weight * s for _, _, s in q) / sum(f + weight * s for _, f, s in q),
            "first_stage": sum(f for _, f, _ in q) / len(q),
            "shortcut": sum(s for _, _, s in q) / len(q),
        }
        for q in quarters
        if q
    ]


def evaluate(args: argparse.Namespace, dataset: Path, ckpt: Path, name: str) -> dict:
    raw = yaml.safe_load(Path(OFFLINE).read_text())
    raw.update(
        name=name,
        checkpoint=str(ckpt),
        dataset=str(dataset),
        windows=args.windows,
        out_dir=str(args.out / f"offline_{name}"),
        progress=False,
        torch_threads=1,
    )
    raw["velocity_field"]["windows"] = min(32, args.windows)
    raw["integration"].update(windows=args.ie_windows, draws=args.draws)
    raw["modes"].update(windows=args.mode_windows, draws=args.mode_draws)
    raw["distance"].update(
        windows=args.dist_windows, draws=args.dist_draws, references=args.dist_references
    )
    result = OfflineEvaluator(OfflineConfig.model_validate(raw)).run()
    print(format_table(result.report))
    return result.report


def evaluate_start(args: argparse.Namespace, dataset: Path, ckpt: Path, name: str) -> dict:
    """Mode coverage and energy distance on the first `--start-frames` frames of every held-out
    episode: there both arms are still at rest, the state does not yet tell the mode, and a
    faithful sampler must land on either (later frames show the mode in the state)."""
    raw = yaml.safe_load(Path(OFFLINE).read_text())
    raw.update(
        name=f"{name} episode start",
        checkpoint=str(ckpt),
        dataset=str(dataset),
        windows=None,
        start_frames=args.start_frames,
        out_dir=str(args.out / f"offline_start_{name}"),
        progress=False,
        torch_threads=1,
    )
    raw["velocity_field"]["enabled"] = False
    raw["integration"]["enabled"] = False
    raw["modes"].update(windows=10_000, draws=args.start_draws)
    raw["distance"].update(windows=10_000, draws=args.start_draws, references=args.dist_references)
    result = OfflineEvaluator(OfflineConfig.model_validate(raw)).run()
    print(format_table(result.report))
    return result.report


def cached(path: Path, names: list[str], make) -> dict[str, dict]:
    """Reports from `path` when it holds every model's (--reuse-reports), else evaluated."""
    if path.exists():
        old = json.loads(path.read_text())
        if set(names) <= set(old):
            print(f"reports: reusing {path}")
            return {n: old[n] for n in names}
    reports = {n: make(n) for n in names}
    path.write_text(json.dumps(json_safe(reports), indent=2) + "\n")
    return reports


def start_summary(reports: dict[str, dict]) -> str:
    lines = ["", "=== at episode start (the mode is not yet in the state) ==="]
    for name, rep in reports.items():
        cov, ed = rep["mode_coverage"], rep["distance"]
        keys = [k for k in ("euler10", "two_stage", "euler2") if k in cov["samplers"]]
        lines.append(
            f"{name}: mode coverage over {cov['frames']} frames x {cov['draws']} draws "
            f"(data freq {cov['data_freq']}): "
            + ", ".join(
                f"{k} covered {cov['samplers'][k]['covered']:.3f} on-mode "
                f"{cov['samplers'][k]['on_mode']:.3f} freq {cov['samplers'][k]['sampled_freq']}"
                for k in keys
            )
        )
        c10, cts, c2 = (cov["samplers"][k]["covered"] for k in ("euler10", "two_stage", "euler2"))
        if c10 > 0:
            within = abs(cts - c10) <= TARGET_COVERAGE * c10
            short = c2 < c10 * (1 - TARGET_COVERAGE)
            lines.append(
                f"{name}: two-stage coverage {'within' if within else 'not within'} 10% of "
                f"Euler-10's ({cts:.3f} vs {c10:.3f}); Euler-2 {c2:.3f} "
                f"({'short' if short else 'not short'} of it)"
            )
        else:
            lines.append(f"{name}: Euler-10 covers no frame: the coverage target is n/a")
        lines.append(
            f"{name}: energy distance over {ed['windows']} frames: "
            + ", ".join(
                f"{k} {ed['samplers'][k]['mean']:.4f}" for k in [*keys, "demo mean (collapsed)"]
            )
        )
    return "\n".join(lines)


def unimodal_field(args: argparse.Namespace) -> dict | None:
    """The velocity field of the shipped unimodal checkpoint on its own held-out data (the
    same 10-NFE Euler analysis, 32 windows), or None when either is missing."""
    ckpt, data = args.unimodal_checkpoint, args.unimodal_dataset
    if ckpt is None or data is None or not ckpt.is_file() or not (data / "meta").is_dir():
        print(f"unimodal velocity field skipped: {ckpt} or {data} missing")
        return None
    raw = yaml.safe_load(Path(UNIMODAL_OFFLINE).read_text())
    raw.update(
        name="unimodal",
        checkpoint=str(ckpt),
        dataset=str(data),
        windows=64,
        samplers=[{"name": "euler", "params": {"steps": 10}, "label": "euler10"}],
        reference=None,
        out_dir=str(args.out / "offline_unimodal"),
        progress=False,
        torch_threads=1,
        fk=None,
    )
    raw["velocity_field"].update(enabled=True, steps=10, windows=32)
    raw["spread"]["enabled"] = False
    return OfflineEvaluator(OfflineConfig.model_validate(raw)).run().report["velocity_field"]


def summary(reports: dict[str, dict], shares: dict[str, list[dict]]) -> str:
    lines = ["", "=== two-stage on multimodal insertion: the issue's ratios ==="]
    for name, rep in reports.items():
        ie = rep["integration"]["samplers"]
        cov = rep["mode_coverage"]["samplers"]
        ts, e2 = ie["two_stage"]["mean"], ie["euler2"]["mean"]
        ratio = ts / e2 if e2 else float("nan")
        met = "met" if ratio <= TARGET_IE else "missed"
        lines.append(
            f"{name}: integration error vs Euler-100: two-stage {ts:.5f}, local-v ablation "
            f"{ie['two_stage local-v']['mean']:.5f}, Euler-2 {e2:.5f}, uniform-2 "
            f"{ie['uniform2']['mean']:.5f}, Euler-10 {ie['euler10']['mean']:.5f}, Euler-200 "
            f"check {ie['euler200 (check)']['mean']:.5f}; two-stage / Euler-2 {ratio:.3f} "
            f"(<= {TARGET_IE}: {met})"
        )
        c10, cts, c2 = (cov[k]["covered"] for k in ("euler10", "two_stage", "euler2"))
        within = abs(cts - c10) <= TARGET_COVERAGE * c10 if c10 > 0 else None
        verdict = {True: "within 10%", False: "not within 10%", None: "n/a: Euler-10 covers none"}
        on = {k: cov[k]["on_mode"] for k in ("euler10", "two_stage", "euler2")}
        lines.append(
            f"{name}: on-mode share of draws: " + ", ".join(f"{k} {v:.3f}" for k, v in on.items())
        )
        lines.append(
            f"{name}: mode coverage (frames whose draws hit both modes, "
            f"{rep['mode_coverage']['frames']} frames): Euler-10 {c10:.3f}, two-stage {cts:.3f} "
            f"({verdict[within]}), Euler-2 {c2:.3f} "
            f"({'short' if c2 < c10 * (1 - TARGET_COVERAGE) else 'not short'} of Euler-10), "
            f"local-v {cov['two_stage local-v']['covered']:.3f}"
        )
        ed = rep["distance"]["samplers"]
        keys = ("euler10", "two_stage", "euler2", "two_stage local-v", "demo mean (collapsed)")
        lines.append(
            f"{name}: energy distance to the demonstrations ({rep['distance']['windows']} "
            f"frames, {rep['distance']['multimodal_frames']} multimodal), mean / multimodal "
            "frames: "
            + ", ".join(f"{k} {ed[k]['mean']:.4f} / {_f(ed[k]['multimodal_mean'])}" for k in keys)
        )
        if shares.get(name):
            q = ", ".join(
                f"steps {r['steps']}: {r['share']:.2e} (first stage {r['first_stage']:.4f}, "
                f"shortcut {r['shortcut']:.5f})"
                for r in shares[name]
            )
            lines.append(f"{name}: shortcut share of the two-stage loss by quarter: {q}")
    return "\n".join(lines)


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.4f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/two_stage_multimodal"))
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--val-episodes", type=int, default=6)
    p.add_argument("--steps", type=int, default=1000, help="training steps per model")
    p.add_argument("--finetune-steps", type=int, default=0, help="also fine-tune from the FM model")
    p.add_argument("--windows", type=int, default=64, help="frames of the main table")
    p.add_argument("--ie-windows", type=int, default=24)
    p.add_argument("--draws", type=int, default=2, help="noise draws per integration frame")
    p.add_argument("--mode-windows", type=int, default=32)
    p.add_argument("--mode-draws", type=int, default=8)
    p.add_argument("--dist-windows", type=int, default=32, help="frames of the energy distance")
    p.add_argument("--dist-draws", type=int, default=8)
    p.add_argument("--dist-references", type=int, default=8, help="nearest other episodes")
    p.add_argument(
        "--unimodal-checkpoint",
        type=Path,
        default=Path("checkpoints/default/transfer_cube_state.pt"),
    )
    p.add_argument("--unimodal-dataset", type=Path, default=Path("data/transfer_cube_default"))
    p.add_argument(
        "--start-frames", type=int, default=4, help="first frames per held-out episode (0: off)"
    )
    p.add_argument("--start-draws", type=int, default=16, help="noise draws per start frame")
    p.add_argument(
        "--reuse-reports",
        action="store_true",
        help="print the saved reports.json / reports_start.json instead of evaluating again",
    )
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    start = time.perf_counter()
    dataset = collect(args.out / "data", args.episodes, 10_000 + args.seed)
    ckpts = {
        "TS-scratch": train(args, dataset, "ts_scratch", "two_stage", args.steps),
        "FM-scratch": train(args, dataset, "fm_scratch", "flow_matching", args.steps),
    }
    if args.finetune_steps:
        base = ckpts["FM-scratch"]
        k = args.finetune_steps
        ckpts["TS-finetuned"] = train(args, dataset, "ts_finetune", "two_stage", k, base)
        ckpts["FM-finetuned"] = train(args, dataset, "fm_finetune", "flow_matching", k, base)
    shares = {name: shortcut_share(Path(c).parent) for name, c in ckpts.items()}
    names = list(ckpts)
    if not args.reuse_reports:
        for f in ("reports.json", "reports_start.json"):
            (args.out / f).unlink(missing_ok=True)
    reports = cached(
        args.out / "reports.json", names, lambda n: evaluate(args, dataset, ckpts[n], n)
    )
    print(summary(reports, shares))
    if args.start_frames:
        starts = cached(
            args.out / "reports_start.json",
            names,
            lambda n: evaluate_start(args, dataset, ckpts[n], n),
        )
        print(start_summary(starts))
    fields = {f"{name} (multimodal insertion)": r["velocity_field"] for name, r in reports.items()}
    unimodal = unimodal_field(args)
    if unimodal is not None:
        fields["default (unimodal transfer cube)"] = unimodal
    print("", *format_side_by_side(fields), sep="\n")
    print(
        f"\n{args.episodes} episodes ({args.val_episodes} held out), {args.steps} steps per "
        f"model (fine-tune {args.finetune_steps}), seed {args.seed}; "
        f"{time.perf_counter() - start:.0f} s wall"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
