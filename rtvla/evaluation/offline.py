"""Offline evaluation on held-out demonstrations (the report's sec. 6.2 and Appendix D).

Every selected frame is one independent policy call on its recorded observation (state,
images, prompt); predicted state is never fed back. The chunk's first action (or first K,
`actions_per_window`) is compared with the recorded action(s) at that frame. All samplers see
the same frames and the same initial noise per frame; their calls are interleaved frame by
frame, so load drift on a shared machine hits each alike. Inference time is the wall time of
`FlowPolicy.infer`, mean and median over all calls but each sampler's first.

The velocity-field analysis runs N-NFE Euler on a subset of the same frames and records v_k.
Optional analyses on subsets of the frames, several noise draws each: the integration error
of every sampler against the model's own Euler-100 solution from the same noise
(integration_error.py), the energy distance between each sampler's draws and the
demonstrations at the same observation (distribution_distance.py) and, on multimodal
demonstrations, mode coverage (mode_coverage.py).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import structlog
import torch
from tqdm import tqdm

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.evaluation import velocity_field
from rtvla.evaluation.config import OfflineConfig
from rtvla.evaluation.demo_pool import DemoPool
from rtvla.evaluation.distribution_distance import (
    DistanceAccumulator,
    distance_seed,
    format_distance,
)
from rtvla.evaluation.fk import AlohaFK
from rtvla.evaluation.integration_error import (
    IntegrationAccumulator,
    LocalGridParams,
    LocalVelocityGrid,
    format_integration,
    integration_seed,
)
from rtvla.evaluation.metrics import gripper_metrics, joint_metrics, tcp_metrics
from rtvla.evaluation.mode_coverage import ModeCoverage, ModePool, coverage_seed, format_coverage
from rtvla.evaluation.spread import SpreadAccumulator, format_spread, spread_seed
from rtvla.interfaces.policy import PolicySpec
from rtvla.model.checkpoint import load_checkpoint
from rtvla.plugins.factory import build_sampler
from rtvla.policies.flow import EXTRAS_OF_FEATURE, FlowParams, FlowPolicy
from rtvla.training.data import ACTION, IMAGE_PREFIX, STATE, open_dataset

log = structlog.get_logger("rtvla.offline")

JSON_NAME = "offline.json"
PLOT_NAME = "velocity_field.png"


@dataclass
class OfflineResult:
    report: dict[str, Any]
    json_path: Path
    plot_path: Path | None


def select_episodes(
    config: OfflineConfig,
    available: Sequence[int],
    train_config: dict[str, Any],
    held_out_episodes: Sequence[int] | None = None,
) -> tuple[list[int], str]:
    """The held-out episodes and how they were chosen (`held_out_episodes`: the validation
    episodes a checkpoint records, used when neither episodes nor held_out is set)."""
    available = [int(i) for i in available]
    if config.episodes is not None:
        missing = [i for i in config.episodes if i not in set(available)]
        if missing:
            raise ValueError(
                f"episodes {missing} are not in the dataset (it has {len(available)} episodes: "
                f"{available[0]}..{available[-1]})"
            )
        return sorted(set(config.episodes)), "episodes"
    n = config.held_out
    how = "held_out"
    trained_root = (train_config.get("dataset") or {}).get("root")
    if (
        n is None
        and held_out_episodes
        and trained_root
        and Path(trained_root).resolve() == Path(config.dataset).resolve()
        and set(held_out_episodes) <= set(available)
    ):
        return sorted(int(i) for i in held_out_episodes), "the checkpoint's held-out episodes"
    if n is None:
        trained_on = train_config.get("dataset") or {}
        n = trained_on.get("val_episodes")
        how = "checkpoint val_episodes"
        root = trained_on.get("root")
        if n is not None and (
            trained_on.get("kind") != "lerobot"
            or not root
            or Path(root).resolve() != Path(config.dataset).resolve()
        ):
            how += f", but the checkpoint was trained on {root or trained_on.get('kind')!r}"
            log.warning("held-out split taken from a checkpoint trained on other data", how=how)
    if n is None:
        raise ValueError(
            "no held-out episodes: set episodes or held_out (the checkpoint does not record the "
            "validation split it was trained with)"
        )
    if n > len(available):
        raise ValueError(f"held_out={n} but the dataset has only {len(available)} episodes")
    return available[-n:], f"last {n} ({how})"


def select_windows(
    lengths: dict[int, int], count: int | None, start_frames: int | None = None
) -> list[tuple[int, int]]:
    """(episode, frame) pairs, evenly spaced over all frames of the episodes (all if None);
    with `start_frames`, the first that many frames of every episode instead."""
    if start_frames is not None:
        return [(ep, t) for ep, n in lengths.items() for t in range(min(start_frames, n))]
    frames = [(ep, t) for ep, n in lengths.items() for t in range(n)]
    if not frames:
        raise ValueError("the selected episodes have no frames")
    if count is None or count >= len(frames):
        return frames
    picks = np.unique(np.linspace(0, len(frames) - 1, count).round().astype(int))
    return [frames[i] for i in picks]


def evenly(n_items: int, count: int) -> set[int]:
    """`count` evenly spaced indices into n_items (all of them when count >= n_items)."""
    if count >= n_items:
        return set(range(n_items))
    return set(np.unique(np.linspace(0, n_items - 1, count).round().astype(int)).tolist())


def noise_seed(seed: int, window: int) -> int:
    return (seed * 1_000_003 + window) % (2**63)


def recorded_extras(data: dict, t: int) -> dict:
    """The robot extras a policy may read (e.g. object poses), as the dataset recorded them."""
    return {
        key: np.asarray(data[feature][t])
        for feature, key in EXTRAS_OF_FEATURE.items()
        if feature in data
    }


class OfflineEvaluator:
    """Loads the checkpoint once per sampler and the held-out data once; `run` evaluates."""

    def __init__(self, config: OfflineConfig) -> None:
        self.config = config
        c = config
        if c.torch_threads:
            torch.set_num_threads(c.torch_threads)
        ckpt = load_checkpoint(c.checkpoint)
        self.model_config = mc = ckpt.model_config
        self.checkpoint_step = ckpt.step
        self.source = open_dataset(c.dataset, mc.cameras, ckpt.state_features)
        dataset = self.source.dataset
        shapes = dataset.shapes
        action_dim = int(np.prod(shapes[ACTION]))
        state_dim = int(np.prod(shapes[STATE]))
        self.layout = c.layout.layout()
        self.layout.check(action_dim)
        self.fk = None
        if c.fk is not None:
            if action_dim != 14:
                raise ValueError(
                    f"fk computes ALOHA TCP poses from 14-D actions, the dataset's are "
                    f"{action_dim}-D; set fk: null to skip TCP metrics"
                )
            self.fk = AlohaFK(scene=c.fk.scene)
        if c.actions_per_window > mc.horizon:
            raise ValueError(
                f"actions_per_window={c.actions_per_window} exceeds the chunk length {mc.horizon}"
            )
        self.episodes, self.episode_selection = select_episodes(
            c, dataset.episode_indices, ckpt.train_config, ckpt.held_out_episodes
        )
        lengths = dict(zip(dataset.episode_indices, dataset.lengths.tolist(), strict=True))
        self.windows = select_windows(
            {e: int(lengths[e]) for e in self.episodes}, c.windows, c.start_frames
        )
        spec = PolicySpec(
            action_dim=action_dim,
            state_dim=state_dim,
            control_period=1.0 / dataset.fps,
            cameras=tuple(mc.cameras),
        )
        params = FlowParams(checkpoint=c.checkpoint, device=c.device)
        self.policies = {
            s.display: FlowPolicy(params, spec, build_sampler(s.name, s.params)) for s in c.samplers
        }
        self.recorder = None
        self.vf_windows: set[int] = set()
        if c.velocity_field.enabled:
            euler = build_sampler("euler", {"steps": c.velocity_field.steps})
            self.recorder = velocity_field.RecordingSampler(euler)
            self.vf_policy = FlowPolicy(params, spec, self.recorder)
            self.vf_windows = evenly(len(self.windows), c.velocity_field.windows)
        self.spread: SpreadAccumulator | None = None
        self.spread_windows: set[int] = set()
        if c.spread.enabled:
            self.spread = SpreadAccumulator(self.layout.arm_joints)
            self.spread_windows = evenly(len(self.windows), c.spread.windows)
        self._demos: dict[int, tuple[np.ndarray, np.ndarray]] | None = None
        self._setup_integration(params, spec)
        self._setup_coverage()
        self._setup_distance()

    def _setup_integration(self, params: FlowParams, spec: PolicySpec) -> None:
        """The reference (and check) Euler solvers and the local-velocity ablation rows."""
        c = self.config.integration
        self.integration: IntegrationAccumulator | None = None
        self.int_windows: set[int] = set()
        if not c.enabled:
            return
        ref_label = f"euler{c.reference_steps}"
        self.int_reference = FlowPolicy(
            params, spec, build_sampler("euler", {"steps": c.reference_steps})
        )
        self.extra_policies: dict[str, FlowPolicy] = {}
        if c.check_steps is not None:
            check = build_sampler("euler", {"steps": c.check_steps})
            self.extra_policies[f"euler{c.check_steps} (check)"] = FlowPolicy(params, spec, check)
        if c.local_ablation:
            for s in self.config.samplers:
                if s.name == "two_stage":
                    grid = LocalVelocityGrid(
                        LocalGridParams(
                            tau=s.params.get("tau", 0.3), clip=s.params.get("clip", 20.0)
                        )
                    )
                    label = f"{s.display} local-v"
                    self.extra_policies[label] = FlowPolicy(params, spec, grid)
        scale = self.int_reference.normalizer.action_std.numpy().astype(np.float64)
        self.integration = IntegrationAccumulator(scale, ref_label)
        self.int_windows = evenly(len(self.windows), c.windows)

    def _setup_coverage(self) -> None:
        """Every episode's mode (from its metadata) and its states and actions, as the pool
        each frame's per-mode reference chunks come from."""
        c = self.config.modes
        self.coverage: ModeCoverage | None = None
        self.cov_windows: set[int] = set()
        if not c.enabled:
            return
        dataset = self.source.dataset
        episodes = {}
        self.episode_modes: dict[int, int] = {}
        for i, (states, actions) in self._load_demos().items():
            mode = dataset.episode_meta(i).get(c.column)
            if mode is None:
                raise ValueError(
                    f"modes.enabled needs a per-episode {c.column!r} metadata column; episode "
                    f"{i} of {self.config.dataset} has none (collect with "
                    f"configs/collect_multimodal_*.yaml)"
                )
            episodes[i] = (int(mode), states, actions)
            self.episode_modes[i] = int(mode)
        pool = ModePool(episodes, self.model_config.horizon)
        self.coverage = ModeCoverage(pool, c.min_gap, c.between)
        self.cov_windows = evenly(len(self.windows), c.windows)

    def _load_demos(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Every episode's states (T, S) and actions (T, D), read once for the analyses that
        compare with the demonstrations at the same observation."""
        if self._demos is None:
            self._demos = {}
            for i in self.source.dataset.episode_indices:
                data = self.source.episode(int(i))
                states = np.asarray(data[STATE], dtype=np.float64).reshape(len(data[STATE]), -1)
                actions = np.asarray(data[ACTION], dtype=np.float64)
                self._demos[int(i)] = (states, actions.reshape(len(actions), -1))
        return self._demos

    def _setup_distance(self) -> None:
        """The pool each frame's reference chunks come from (all episodes but the frame's)."""
        c = self.config.distance
        self.distance: DistanceAccumulator | None = None
        self.dist_windows: set[int] = set()
        if not c.enabled:
            return
        demos = self._load_demos()
        if len(demos) - 1 < c.references:
            raise ValueError(
                f"distance.references={c.references} but the dataset has only {len(demos)} "
                f"episodes (each frame's own is left out)"
            )
        self.demo_pool = DemoPool(demos, self.model_config.horizon)
        self.distance = DistanceAccumulator(self.demo_pool.action_scale, c.estimator)
        self.dist_windows = evenly(len(self.windows), c.windows)

    def add_distance(self, request: PolicyRequest, episode: int, window: int) -> None:
        assert self.distance is not None
        c = self.config.distance
        state = np.asarray(request.state, dtype=np.float64)
        refs = self.demo_pool.neighbours(state, c.references, exclude=episode)
        multimodal = None
        if self.coverage is not None:
            pool = self.coverage.pool
            multimodal = pool.gap(pool.references(state, exclude=episode)) >= self.coverage.min_gap
        self.distance.frame(window, refs, multimodal)
        seeds = [distance_seed(self.config.seed, window, j) for j in range(c.draws)]
        for label, policy in self._analysis_policies().items():
            if "(check)" not in label:
                self.distance.add(label, self._draws(policy, request, seeds), refs)

    def _analysis_policies(self) -> dict[str, FlowPolicy]:
        return {**self.policies, **getattr(self, "extra_policies", {})}

    def _draws(self, policy: FlowPolicy, request: PolicyRequest, seeds: list[int]) -> np.ndarray:
        return np.stack(
            [
                np.asarray(policy.infer(replace(request, noise_seed=s)).actions, dtype=np.float64)
                for s in seeds
            ]
        )

    def add_integration(self, request: PolicyRequest, window: int) -> None:
        assert self.integration is not None
        c = self.config.integration
        seeds = [integration_seed(self.config.seed, window, j) for j in range(c.draws)]
        reference = self._draws(self.int_reference, request, seeds)
        chunks = {
            label: self._draws(policy, request, seeds)
            for label, policy in self._analysis_policies().items()
        }
        self.integration.add(window, chunks, reference)

    def add_coverage(self, request: PolicyRequest, episode: int, window: int) -> None:
        assert self.coverage is not None
        refs = self.coverage.frame(np.asarray(request.state, dtype=np.float64), episode)
        if refs is None:
            return
        c = self.config.modes
        seeds = [coverage_seed(self.config.seed, window, j) for j in range(c.draws)]
        mode = self.episode_modes[episode]
        for label, policy in self.policies.items():
            self.coverage.add(label, self._draws(policy, request, seeds), refs, mode)
        for label, policy in getattr(self, "extra_policies", {}).items():
            if "(check)" not in label:  # the reference check is no sampler to compare
                self.coverage.add(label, self._draws(policy, request, seeds), refs, mode)

    def run(self) -> OfflineResult:
        c = self.config
        k = c.actions_per_window
        preds: dict[str, list[np.ndarray]] = {label: [] for label in self.policies}
        times: dict[str, list[float]] = {label: [] for label in self.policies}
        nfe: dict[str, int] = {}
        refs: list[np.ndarray] = []
        by_episode: dict[int, list[tuple[int, int]]] = {}
        for w, (ep, t) in enumerate(self.windows):
            by_episode.setdefault(ep, []).append((w, t))
        bar = tqdm(total=len(self.windows), desc=c.name, unit="frame", disable=not c.progress)
        for ep, frames in by_episode.items():
            data = self.source.episode(ep)
            actions = np.asarray(data[ACTION], dtype=np.float64)
            actions = actions.reshape(len(actions), -1)
            for w, t in frames:
                request = PolicyRequest(
                    request_id=w,
                    state=np.asarray(data[STATE][t], dtype=np.float64).reshape(-1),
                    images={cam: data[IMAGE_PREFIX + cam][t] for cam in self.model_config.cameras},
                    prompt=str(data.get("task", "")),
                    plan=RequestPlan(delay=0, horizon=self.model_config.horizon),
                    noise_seed=noise_seed(c.seed, w),
                    extras=recorded_extras(data, t),
                )
                ref = actions[t : t + k]
                refs.append(ref)
                for label, policy in self.policies.items():
                    start = time.perf_counter()
                    reply = policy.infer(request)
                    times[label].append(time.perf_counter() - start)
                    nfe.setdefault(label, int(reply.info.get("nfe", -1)))
                    preds[label].append(np.asarray(reply.actions, dtype=np.float64)[: len(ref)])
                if w in self.vf_windows:
                    self.vf_policy.infer(request)
                if w in self.spread_windows:
                    self.add_spread(request, ref, w)
                if w in self.int_windows:
                    self.add_integration(request, w)
                if w in self.cov_windows:
                    self.add_coverage(request, ep, w)
                if w in self.dist_windows:
                    self.add_distance(request, ep, w)
                bar.update(1)
        bar.close()
        report = self.report(preds, refs, times, nfe)
        return self.write(report)

    def add_spread(self, request: PolicyRequest, ref: np.ndarray, window: int) -> None:
        assert self.spread is not None
        for label, policy in self.policies.items():
            draws = [
                np.asarray(
                    policy.infer(
                        replace(request, noise_seed=spread_seed(self.config.seed, window, j))
                    ).actions,
                    dtype=np.float64,
                )[: len(ref)]
                for j in range(self.config.spread.draws)
            ]
            self.spread.add(label, np.stack(draws), ref)

    def sampler_metrics(
        self, pred: np.ndarray, ref: np.ndarray, times_s: list[float], nfe: int
    ) -> dict[str, Any]:
        out: dict[str, Any] = {"nfe": nfe}
        out.update(joint_metrics(pred, ref, self.layout))
        out.update(gripper_metrics(pred, ref, self.layout))
        if self.fk is not None:
            out.update(tcp_metrics(self.fk, pred, ref))
        timed = [x * 1000.0 for x in times_s[1:]]  # the first call warms up (allocations, JIT)
        out["infer_ms_mean"] = statistics.fmean(timed) if timed else math.nan
        out["infer_ms_median"] = statistics.median(timed) if timed else math.nan
        out["timed_calls"] = len(timed)
        return out

    def report(
        self,
        preds: dict[str, list[np.ndarray]],
        refs: list[np.ndarray],
        times: dict[str, list[float]],
        nfe: dict[str, int],
    ) -> dict[str, Any]:
        c = self.config
        ref = np.concatenate(refs)
        samplers = {}
        for entry in c.samplers:
            label = entry.display
            m = self.sampler_metrics(np.concatenate(preds[label]), ref, times[label], nfe[label])
            samplers[label] = {"sampler": entry.name, "params": dict(entry.params), **m}
        base = samplers[c.reference_label]
        for m in samplers.values():
            m["joint_mae_ratio"] = _ratio(m["joint_mae"], base["joint_mae"])
            m["speedup"] = _ratio(base["infer_ms_mean"], m["infer_ms_mean"])
        report: dict[str, Any] = {
            "name": c.name,
            "checkpoint": c.checkpoint,
            "checkpoint_step": self.checkpoint_step,
            "dataset": c.dataset,
            "episodes": self.episodes,
            "episode_selection": self.episode_selection,
            "windows": len(self.windows),
            "start_frames": c.start_frames,
            "compared_actions": int(ref.shape[0]),
            "actions_per_window": c.actions_per_window,
            "seed": c.seed,
            "device": c.device,
            "torch_threads": torch.get_num_threads(),
            "reference": c.reference_label,
            "tcp": self.fk is not None,
            "samplers": samplers,
        }
        if self.recorder is not None:
            report["velocity_field"] = velocity_field.summarize(self.recorder.calls)
        if self.spread is not None:
            report["spread"] = self.spread.summarize(self.config.spread.draws)
        if self.integration is not None:
            report["integration"] = self.integration.summarize(self.config.integration.draws)
        if self.coverage is not None:
            report["mode_coverage"] = self.coverage.summarize(self.config.modes.draws)
        if self.distance is not None:
            d = self.config.distance
            report["distance"] = self.distance.summarize(d.draws, d.references)
        return report

    def write(self, report: dict[str, Any]) -> OfflineResult:
        out = Path(self.config.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        plot_path = None
        if "velocity_field" in report:
            plot_path = velocity_field.plot(
                report["velocity_field"],
                out / PLOT_NAME,
                title=f"{self.config.name}: {report['velocity_field']['steps']}-NFE Euler, "
                f"{report['velocity_field']['windows']} windows",
            )
            report["velocity_field"]["plot"] = str(plot_path)
        json_path = out / JSON_NAME
        json_path.write_text(json.dumps(json_safe(report), indent=2) + "\n")
        return OfflineResult(report, json_path, plot_path)


def evaluate(config: OfflineConfig) -> OfflineResult:
    return OfflineEvaluator(config).run()


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def json_safe(value: Any) -> Any:
    """NaN and inf become null: JSON has no such numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    return value


# --- console tables ---------------------------------------------------------------------

COLUMNS = [
    ("NFE", "nfe", "{:d}"),
    ("MAE rad", "joint_mae", "{:.5f}"),
    ("RMSE", "joint_rmse", "{:.5f}"),
    ("P95", "joint_p95", "{:.5f}"),
    ("max", "joint_max", "{:.5f}"),
    ("grip L", "gripper_mae_left", "{:.5f}"),
    ("grip R", "gripper_mae_right", "{:.5f}"),
    ("TCP L mm", "tcp_trans_mm_left", "{:.3f}"),
    ("TCP R mm", "tcp_trans_mm_right", "{:.3f}"),
    ("rot L deg", "tcp_rot_deg_left", "{:.3f}"),
    ("rot R deg", "tcp_rot_deg_right", "{:.3f}"),
    ("ms", "infer_ms_mean", "{:.3f}"),
    ("MAE/ref", "joint_mae_ratio", "{:.3f}"),
    ("speedup", "speedup", "{:.3f}"),
]


def _cell(fmt: str, value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return fmt.format(value)


def format_table(report: dict[str, Any]) -> str:
    """The per-sampler metrics, one row each, and the velocity-field steps if present."""
    cols = [col for col in COLUMNS if any(col[1] in m for m in report["samplers"].values())]
    rows = [["sampler", *(name for name, _, _ in cols)]]
    for label, m in report["samplers"].items():
        rows.append([label, *(_cell(fmt, m.get(key)) for _, key, fmt in cols)])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        f"{report['name']}: {report['windows']} frames of episodes {report['episodes']} "
        f"({report['compared_actions']} actions), checkpoint step {report['checkpoint_step']}, "
        f"ratios vs {report['reference']}; joints rad, grippers command units, "
        f"ms excludes each sampler's first call"
    ]
    for i, row in enumerate(rows):
        lines.append(
            "  ".join(
                cell.ljust(w) if j == 0 else cell.rjust(w)
                for j, (cell, w) in enumerate(zip(row, widths, strict=True))
            )
        )
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    vf = report.get("velocity_field")
    if vf:
        lines.append("")
        lines.append(
            f"velocity field, {vf['steps']}-NFE Euler over {vf['windows']} windows "
            "(normalized action space):"
        )
        lines.append("  k   r_k (mean +- std)    theta_k deg (mean +- std)")
        for i in range(vf["steps"]):
            theta = (
                f"{vf['theta_deg_mean'][i - 1]:8.3f} +- {vf['theta_deg_std'][i - 1]:.3f}"
                if i > 0
                else "       -"
            )
            lines.append(f"  {i + 1:<3d} {vf['r_mean'][i]:8.4f} +- {vf['r_std'][i]:.4f}   {theta}")
    if report.get("spread"):
        lines += ["", *format_spread(report["spread"])]
    if report.get("integration"):
        lines += ["", *format_integration(report["integration"])]
    if report.get("mode_coverage"):
        lines += ["", *format_coverage(report["mode_coverage"])]
    if report.get("distance"):
        lines += ["", *format_distance(report["distance"])]
    return "\n".join(lines)
