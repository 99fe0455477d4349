"""The training loop: seeded, AdamW + warm-up/cosine + grad clipping, validation on held-out
episodes, periodic checkpoints, exact resume."""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import structlog
import torch
from tqdm import tqdm

from rtvla.config.models import PluginRef
from rtvla.interfaces.base import validate_params
from rtvla.interfaces.objective import Objective
from rtvla.model.checkpoint import (
    Checkpoint,
    CheckpointError,
    git_revision,
    load_checkpoint,
    save_checkpoint,
)
from rtvla.model.policy import FlowPolicyModel
from rtvla.plugins.factory import build_sampler
from rtvla.plugins.registry import load_plugin
from rtvla.training.augment import random_shift
from rtvla.training.auxiliary import auxiliary_errors, auxiliary_loss
from rtvla.training.config import TrainConfig
from rtvla.training.data import (
    EpisodeSource,
    WindowSampler,
    conditions_of,
    episode_indices,
    first_episodes,
    open_dataset,
    split_episodes,
)
from rtvla.training.evaluate import sampled_action_mse, validation_loss
from rtvla.training.scenes import render_scenes, scene_position_error
from rtvla.training.schedule import learning_rate
from rtvla.training.synthetic import generate_episodes

log = structlog.get_logger("rtvla.train")


@dataclass
class TrainResult:
    checkpoint: Path
    step: int
    history: list[dict] = field(default_factory=list)  # one entry per validation
    steps_per_s: float = float("nan")


def build_source(config: TrainConfig) -> EpisodeSource:
    d = config.dataset
    if d.kind == "generated":
        g = d.generated
        return generate_episodes(
            g.episodes,
            g.length,
            dim=config.model.action_dim,
            fps=g.fps,
            frequency_hz=g.frequency_hz,
            cameras=tuple(config.model.cameras),
            image_size=g.image_size,
            seed=g.seed,
        )
    extra = config.auxiliary.features if config.auxiliary else ()
    return open_dataset(str(d.root), config.model.cameras, d.state_features, extra)


def build_objective(config: TrainConfig) -> Objective:
    cls = load_plugin("objectives", config.objective.name)
    return cls(validate_params(cls, config.objective.params, "objective.params"))


# Config keys a resumed run may change: where and how it runs, not what it computes.
RESUME_FREE_KEYS = (
    "name",
    "out_dir",
    "checkpoint_every",
    "log_every",
    "device",
    "torch_threads",
    "progress",
    "init_from",
    "dataset.root",  # the data itself is compared by fingerprint
    "validation.samplers",  # extra metrics only
)


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        out.update(_flatten(v, key) if isinstance(v, dict) and v else {key: v})
    return out


def run_differences(saved: dict[str, Any], config: TrainConfig) -> list[str]:
    """Keys of the training config that differ from a checkpoint's and change the run,
    as "key: saved != now" (the model config is compared by `load_checkpoint`)."""
    now = _flatten(config.model_dump(mode="json"))
    try:  # keys added to the schema since the checkpoint was saved take their defaults
        saved = TrainConfig.model_validate(saved).model_dump(mode="json")
    except ValueError:
        saved = json.loads(json.dumps(saved))
    before = _flatten(saved)
    free = (*RESUME_FREE_KEYS, "model")

    def changes_run(key: str) -> bool:
        return not any(key == f or key.startswith(f + ".") for f in free)

    diffs = []
    for key in sorted(set(now) | set(before)):
        if changes_run(key) and now.get(key, "<unset>") != before.get(key, "<unset>"):
            diffs.append(f"{key}: {before.get(key, '<unset>')!r} != {now.get(key, '<unset>')!r}")
    return diffs


def sampler_labels(refs: list[PluginRef]) -> dict[str, PluginRef]:
    """Metric labels for validation samplers: the plugin name, with its params where the same
    plugin is listed twice (Euler-5 and Euler-10 would otherwise overwrite each other)."""
    names = [ref.name for ref in refs]
    labels = {}
    for ref in refs:
        label = ref.name
        if names.count(ref.name) > 1:
            label += "".join(f"_{k}{v}" for k, v in sorted((ref.params or {}).items()))
        if label in labels:
            raise ValueError(f"validation.samplers lists {label!r} twice")
        labels[label] = ref
    return labels


class Trainer:
    """One training run. `resume` continues a checkpoint exactly: it refuses a training config
    or data that would change the run, unless `fine_tune` (deliberate fine-tuning: new data
    then gets normalization stats of its own)."""

    def __init__(
        self,
        config: TrainConfig,
        source: EpisodeSource | None = None,
        resume: str | Path | None = None,
        fine_tune: bool = False,
    ) -> None:
        self.config = config
        c = config
        # the code this run imported, recorded once (the tree may change while it trains)
        self.git_revision = git_revision()
        if c.torch_threads:
            torch.set_num_threads(c.torch_threads)
        self.device = torch.device(c.device)
        self.out_dir = Path(c.out_dir)
        ckpt = self._load_resume(resume) if resume is not None else None
        # loaded (and checked against the model config) before minutes of video decoding
        init = self._load_init(c.init_from) if ckpt is None and c.init_from else None
        if ckpt is not None and not fine_tune:
            diffs = run_differences(ckpt.train_config, c)
            if diffs:
                raise CheckpointError(
                    f"cannot resume from {resume}: the training config changed in ways that "
                    "change the run (checkpoint != now): "
                    + "; ".join(diffs)
                    + ". Use the checkpoint's values, or pass --fine-tune to train on anyway"
                )
        self.source = source if source is not None else build_source(c)
        self.objective = build_objective(c)
        self.val_samplers = {
            label: build_sampler(ref.name, ref.params)
            for label, ref in sampler_labels(c.validation.samplers).items()
        }
        indices = episode_indices(self.source)
        conditions = dict(zip(indices, conditions_of(self.source, indices), strict=True))
        train_eps, val_eps = split_episodes(
            indices, list(conditions.values()), c.dataset.val_episodes
        )
        if c.dataset.train_episodes is not None:
            train_eps = first_episodes(
                train_eps, [conditions[i] for i in train_eps], c.dataset.train_episodes
            )
        self.held_out_episodes = val_eps
        log.info("episodes", train=len(train_eps), held_out=len(val_eps))
        features = c.dataset.state_features
        aux = c.auxiliary.features if c.auxiliary else ()
        aux_target = c.auxiliary.target if c.auxiliary else "frame"
        self.train_data = WindowSampler(
            self.source, train_eps, c.model, None, features, aux, aux_target=aux_target
        )
        # an objective may ask for longer windows (VLASH's offset augmentation)
        self.train_data.future_ticks = int(getattr(self.objective, "future_ticks", 0))
        val_data = WindowSampler(
            self.source,
            val_eps,
            c.model,
            self.train_data.normalizer,
            features,
            aux,
            self.train_data.aux_stats,
            aux_target,
        )
        self.data_fingerprint = hashlib.blake2b(
            (self.train_data.fingerprint + val_data.fingerprint).encode(), digest_size=16
        ).hexdigest()
        self.normalizer = self.train_data.normalizer  # fitted on the training episodes only
        if ckpt is not None:
            self._check_data(ckpt, resume, fine_tune)
        if self.normalizer is not self.train_data.normalizer:
            self.train_data.set_normalizer(self.normalizer)
            val_data.set_normalizer(self.normalizer)
        self.val_batches = [
            b.to(self.device)
            for b in val_data.fixed_batches(c.validation.windows, c.validation.batch_size)
        ]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(c.seed)
            self.model = FlowPolicyModel(c.model).to(self.device)
        self.optimizer = torch.optim.AdamW(
            self.model.parameters(),
            lr=c.optimizer.lr,
            betas=c.optimizer.betas,
            eps=c.optimizer.eps,
            weight_decay=c.optimizer.weight_decay,
        )
        self.generator = torch.Generator().manual_seed(c.seed)
        scenes = c.auxiliary.scenes if c.auxiliary is not None else None
        self.scenes = self.val_scenes = None
        if scenes is not None:  # rendered once; the same scenes on every resume
            self.scenes = render_scenes(scenes, c.model, progress=c.progress)
            self.val_scenes = render_scenes(scenes, c.model, held_out=True, progress=c.progress)
        self.step = 0
        self.best_val = math.inf
        if ckpt is not None:
            self._resume(ckpt, resume)
        elif init is not None:
            self.model.load_state_dict(init.model_state)
            log.info("initialized weights", checkpoint=str(c.init_from), its_step=init.step)
        self._drop_metrics_after(self.step)
        if ckpt is None and scenes is not None and scenes.pretrain_steps:
            self.pretrain_on_scenes(scenes.pretrain_steps)

    def pretrain_on_scenes(self, steps: int) -> None:
        """The image stems and the auxiliary head alone on the rendered scenes (own Adam,
        constant optimizer.lr), so the keypoints find the object before the objective's
        gradients arrive. Logged as step-0 records `pretrain_scene_*`."""
        encoder = self.model.prefix_encoder
        params = [*encoder.keypoint_stems.parameters(), *encoder.aux_head.parameters()]
        optimizer = torch.optim.Adam(params, lr=self.config.optimizer.lr)
        self.model.train()
        losses = []
        for _ in tqdm(range(steps), desc="scene pretraining", disable=not self.config.progress):
            loss = self._scene_loss()
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(float(loss.detach()))
        self.model.zero_grad(set_to_none=True)
        error = self.validate_scenes()
        record = {
            "step": 0,
            "pretrain_scene_steps": steps,
            "pretrain_scene_aux_loss": sum(losses[-50:]) / len(losses[-50:]),
            "pretrain_val_scene_position_error": error,
        }
        self._write_metrics(record)
        log.info("scene pretraining done", **record)

    def _load_init(self, path: str | Path) -> Checkpoint:
        try:
            return load_checkpoint(path, expect=self.config.model)
        except CheckpointError as exc:
            raise CheckpointError(f"init_from: {exc}") from exc

    def _load_resume(self, path: str | Path) -> Checkpoint:
        try:
            ckpt = load_checkpoint(path, expect=self.config.model)
        except CheckpointError as exc:
            raise CheckpointError(f"cannot resume: {exc}") from exc
        if ckpt.optimizer_state is None or ckpt.generator_state is None:
            raise CheckpointError(f"cannot resume from {path}: it holds weights only")
        return ckpt

    def _check_data(self, ckpt: Checkpoint, path: str | Path | None, fine_tune: bool) -> None:
        """Same data: keep the checkpoint's normalizer (the weights were trained in it). New
        data: refuse, or with `fine_tune` keep the stats just fitted to it."""
        if ckpt.data_fingerprint is None:
            log.warning(
                "checkpoint records no data fingerprint: cannot check the data is the same",
                checkpoint=str(path),
            )
        elif ckpt.data_fingerprint != self.data_fingerprint:
            if not fine_tune:
                raise CheckpointError(
                    f"cannot resume from {path}: the training data changed (checkpoint data "
                    f"{ckpt.data_fingerprint} != now {self.data_fingerprint}; held-out episodes "
                    f"{ckpt.held_out_episodes} vs {self.held_out_episodes}). Pass --fine-tune to "
                    "fine-tune on the new data (normalization stats are then recomputed)"
                )
            log.warning(
                "fine-tuning on new data: normalization stats recomputed over its training "
                "episodes (the checkpoint's are replaced)",
                checkpoint=str(path),
            )
            return
        self.normalizer = ckpt.normalizer

    def _resume(self, ckpt: Checkpoint, path: str | Path | None) -> None:
        self.model.load_state_dict(ckpt.model_state)
        self.optimizer.load_state_dict(ckpt.optimizer_state)
        self.generator.set_state(ckpt.generator_state)
        self.step = ckpt.step
        self.best_val = ckpt.metrics.get("best_val_loss", math.inf)
        log.info("resumed", checkpoint=str(path), step=self.step)

    def _drop_metrics_after(self, step: int) -> None:
        """metrics.jsonl keeps only records up to `step`: steps a resumed (or restarted) run
        computes again are logged once."""
        path = self.out_dir / "metrics.jsonl"
        if not path.exists():
            return
        kept = []
        for line in path.read_text().splitlines():
            try:
                if int(json.loads(line).get("step", 0)) <= step:
                    kept.append(line)
            except (ValueError, AttributeError):
                continue
        path.write_text("".join(x + "\n" for x in kept))

    def checkpoint(self, metrics: dict[str, float] | None = None) -> Checkpoint:
        return Checkpoint(
            model_config=self.config.model,
            normalizer=self.normalizer,
            model_state=self.model.state_dict(),
            train_config=self.config.model_dump(mode="json"),
            git_revision=self.git_revision,
            step=self.step,
            optimizer_state=self.optimizer.state_dict(),
            generator_state=self.generator.get_state(),
            metrics={"best_val_loss": self.best_val, **(metrics or {})},
            data_fingerprint=self.data_fingerprint,
            held_out_episodes=list(self.held_out_episodes),
        )

    def validate(self) -> dict[str, float]:
        v = self.config.validation
        metrics = {
            "step": self.step,
            "val_loss": validation_loss(self.model, self.val_batches, v.seed),
        }
        for name, sampler in self.val_samplers.items():
            metrics[f"val_action_mse_{name}"] = sampled_action_mse(
                self.model, self.val_batches, sampler, v.seed
            )
        if self.config.auxiliary is not None:
            metrics.update(
                auxiliary_errors(self.model, self.val_batches, self.train_data.aux_stats)
            )
        if self.val_scenes is not None:
            metrics["val_scene_position_error"] = self.validate_scenes()
        return metrics

    def validate_scenes(self) -> float:
        """Median position error (m) of the auxiliary head on the held-out scenes."""
        images, poses = self.val_scenes.take(torch.arange(len(self.val_scenes)))
        with torch.no_grad():
            pred = self.model.prefix_encoder.auxiliary(self._on_device(images))
        return scene_position_error(pred.cpu(), poses, self.train_data.aux_stats)

    def _on_device(self, images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {cam: v.to(self.device) for cam, v in images.items()}

    def _augment(self, images: dict[str, torch.Tensor]) -> None:
        """Random-shift every camera's images in place of the dict's entries."""
        if self.config.augment.random_shift:
            for cam in sorted(images):
                images[cam] = random_shift(
                    images[cam], self.config.augment.random_shift, self.generator
                )

    def _scene_loss(self) -> torch.Tensor:
        """The auxiliary head's MSE (normalized units) on a batch of rendered scenes."""
        sc = self.config.auxiliary.scenes
        index = torch.randint(0, len(self.scenes), (sc.batch_size,), generator=self.generator)
        images, poses = self.scenes.take(index)
        self._augment(images)
        pred = self.model.prefix_encoder.auxiliary(self._on_device(images))
        target = self.train_data.aux_stats.normalize(poses).to(self.device)
        return torch.nn.functional.mse_loss(pred, target)

    def _write_metrics(self, record: dict) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        with open(self.out_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(record) + "\n")

    def train_step(self) -> dict[str, float]:
        c = self.config
        lr = learning_rate(self.step, c.optimizer, c.steps)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        batch = self.train_data.sample(c.batch_size, self.generator).to(self.device)
        self._augment(batch.prefix.images)
        self.model.train()
        with self.model.capture_encodes() as caches:
            loss, metrics = self.objective.loss(self.model, batch, self.generator)
        if c.auxiliary is not None:
            aux_loss = auxiliary_loss(caches, batch)
            loss = loss + c.auxiliary.weight * aux_loss
            metrics["aux_loss"] = float(aux_loss.detach())
        if self.scenes is not None:
            scene_loss = self._scene_loss()
            loss = loss + c.auxiliary.scenes.weight * scene_loss
            metrics["scene_aux_loss"] = float(scene_loss.detach())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if c.optimizer.grad_clip is not None:
            norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), c.optimizer.grad_clip)
            metrics["grad_norm"] = float(norm)
        self.optimizer.step()
        self.step += 1
        return {"loss": float(loss.detach()), "lr": lr, **metrics}

    def run(self, steps: int | None = None) -> TrainResult:
        """Train until `steps` (default: the config's) and return the last checkpoint."""
        c = self.config
        end = min(steps if steps is not None else c.steps, c.steps)
        history: list[dict] = []
        last = self.out_dir / "last.pt"
        bar = tqdm(
            total=end,
            initial=self.step,
            desc=c.name,
            unit="step",
            disable=not c.progress,
            dynamic_ncols=True,
        )
        compute_s, computed = 0.0, 0
        ema = None
        while self.step < end:
            t0 = time.perf_counter()
            m = self.train_step()
            compute_s += time.perf_counter() - t0
            computed += 1
            ema = m["loss"] if ema is None else 0.95 * ema + 0.05 * m["loss"]
            bar.update(1)
            final = self.step == c.steps  # a partial run's end is not a validation point,
            # so best.pt does not depend on how the run was split into resumed parts
            if self.step % c.log_every == 0 or final:
                bar.set_postfix(
                    loss=f"{ema:.4f}", lr=f"{m['lr']:.2e}", sps=f"{computed / compute_s:.1f}"
                )
                self._write_metrics({"step": self.step, **m})
            if self.step % c.validation.every == 0 or final:
                vm = self.validate()
                vm["steps_per_s"] = computed / compute_s
                history.append(vm)
                self._write_metrics(vm)
                bar.write(
                    f"step {self.step}: "
                    + ", ".join(f"{k} {v:.4f}" for k, v in vm.items() if k != "step")
                )
                if vm["val_loss"] < self.best_val:
                    self.best_val = vm["val_loss"]
                    save_checkpoint(self.out_dir / "best.pt", self.checkpoint(vm))
            if self.step % c.checkpoint_every == 0 or self.step == end:
                save_checkpoint(last, self.checkpoint())
        bar.close()
        if self.step == c.steps:  # finished: a weights-only file, a third the size, to ship
            weights = self.checkpoint()
            weights.optimizer_state = weights.generator_state = None
            save_checkpoint(self.out_dir / "model.pt", weights)
        sps = computed / compute_s if computed else float("nan")
        return TrainResult(last, self.step, history, sps)
