"""Episodes in, training batches out.

An `EpisodeSource` is anything shaped like `rtvla.datasets.LeRobotDataset`: `num_episodes`,
`fps`, `episode(i)` -> {"observation.state": (T, S), "action": (T, D), "timestamp": (T,),
"observation.images.<cam>": (T, H, W, 3) uint8, "task": str}, and `stats`. `InMemoryEpisodes`
holds generated or hand-made episodes the same way.

`WindowSampler` turns frames into (state, images, prompt, action chunk of H) examples; a chunk
that runs past its episode's end is padded with the last action and masked out of the loss.
The model's state input is `state_features` concatenated (by default observation.state
alone; e.g. plus observation.environment_state for a policy that sees object poses).

The normalization statistics come from the training windows themselves (`WindowSampler` fits
them when given no normalizer), never from the dataset's `stats.json`, which covers the
held-out episodes too. `split_episodes` holds out the latest episodes of every task condition
by episode index (`dataset.episode_indices`, which need not start at 0).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import PrefixInputs
from rtvla.model.prefix import prepare_images
from rtvla.model.tokenizer import ByteTokenizer

STATE = "observation.state"
ACTION = "action"
IMAGE_PREFIX = "observation.images."


class EpisodeSource(Protocol):
    @property
    def num_episodes(self) -> int: ...

    @property
    def fps(self) -> float: ...

    @property
    def stats(self) -> Mapping[str, Mapping[str, np.ndarray]]: ...

    def episode(self, i: int) -> dict[str, Any]: ...


def episode_indices(source: EpisodeSource) -> list[int]:
    """The indices `source.episode(i)` accepts (a LeRobot dataset's need not start at 0)."""
    indices = getattr(source, "episode_indices", None)
    return [int(i) for i in (indices if indices is not None else range(source.num_episodes))]


def episode_condition(source: EpisodeSource, index: int) -> str:
    """The episode's task condition: its `condition` metadata (what `rtvla collect` records),
    else its task text, read from the metadata row when the source has one (no decoding)."""
    meta = getattr(source, "episode_meta", None)
    if meta is not None:
        row = meta(index)
        if row.get("condition") is not None:
            return str(row["condition"])
        tasks = row.get("tasks") or []
        if len(tasks) > 0:
            return str(tasks[0])
    ep = source.episode(index)
    return str(ep.get("condition") or ep.get("task", ""))


def compute_stats(episodes: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    """mean/std/min/max of every float feature over all frames of all episodes."""
    keys = [k for k, v in episodes[0].items() if isinstance(v, np.ndarray) and v.ndim == 2]
    stats = {}
    for key in keys:
        x = np.concatenate([np.asarray(ep[key], dtype=np.float64) for ep in episodes])
        stats[key] = {
            "mean": x.mean(0),
            "std": x.std(0),
            "min": x.min(0),
            "max": x.max(0),
        }
    return stats


class InMemoryEpisodes:
    """Episodes held as dicts of numpy arrays, with LeRobotDataset's reading API."""

    def __init__(self, episodes: Sequence[dict[str, Any]], fps: float) -> None:
        if not episodes:
            raise ValueError("InMemoryEpisodes needs at least one episode")
        for i, ep in enumerate(episodes):
            for key in (STATE, ACTION):
                if key not in ep:
                    raise ValueError(f"episode {i} has no {key!r} (keys: {sorted(ep)})")
            if len(ep[STATE]) != len(ep[ACTION]):
                raise ValueError(f"episode {i}: state and action lengths differ")
        self._episodes = list(episodes)
        self._fps = float(fps)
        self._stats = compute_stats(self._episodes)

    @property
    def num_episodes(self) -> int:
        return len(self._episodes)

    @property
    def fps(self) -> float:
        return self._fps

    @property
    def stats(self) -> dict[str, dict[str, np.ndarray]]:
        return self._stats

    @property
    def episode_indices(self) -> list[int]:
        return list(range(len(self._episodes)))

    def episode(self, i: int) -> dict[str, Any]:
        return self._episodes[i]

    def episode_meta(self, i: int) -> dict[str, Any]:
        ep = self._episodes[i]
        return {"condition": ep.get("condition"), "tasks": [str(ep.get("task", ""))]}


def state_stats(
    stats: Mapping[str, Mapping[str, np.ndarray]], features: Sequence[str]
) -> dict[str, Mapping[str, np.ndarray]]:
    """Stats with `observation.state` replaced by the concatenated mean/std of `features`
    (what `Normalizer.from_stats` takes for a model whose state input is that vector)."""
    missing = [k for k in features if k not in stats or "mean" not in stats[k]]
    if missing:
        raise ValueError(f"dataset stats lack state features {missing} (have {sorted(stats)})")
    out = dict(stats)
    out[STATE] = {
        key: np.concatenate(
            [np.asarray(stats[k][key], dtype=np.float64).reshape(-1) for k in features]
        )
        for key in ("mean", "std")
    }
    return out


class LeRobotSource:
    """A LeRobot dataset (v3.0 or v2.1, through `rtvla.datasets`) that loads only the state
    features, the actions and the cameras the model uses (no video decoding for state-only
    models)."""

    def __init__(
        self,
        root: str,
        cameras: Sequence[str] = (),
        state_features: Sequence[str] = (STATE,),
        extra_features: Sequence[str] = (),
    ) -> None:
        from rtvla.datasets import LeRobotDataset

        self.dataset = LeRobotDataset(root)
        features = self.dataset.features
        self.keys = list(dict.fromkeys([*state_features, *extra_features, STATE, ACTION]))
        self.keys += [IMAGE_PREFIX + c for c in cameras]
        missing = [k for k in self.keys if k not in features]
        if missing:
            raise ValueError(f"dataset {root} lacks {missing} (has {sorted(features)})")

    @property
    def num_episodes(self) -> int:
        return self.dataset.num_episodes

    @property
    def fps(self) -> float:
        return self.dataset.fps

    @property
    def stats(self) -> Mapping[str, Mapping[str, np.ndarray]]:
        return self.dataset.stats

    @property
    def episode_indices(self) -> list[int]:
        return list(self.dataset.episode_indices)

    def episode(self, i: int) -> dict[str, Any]:
        return self.dataset.episode(i, keys=self.keys)

    def episode_meta(self, i: int) -> dict[str, Any]:
        return self.dataset.episode_meta(i)


def open_dataset(
    root: str,
    cameras: Sequence[str] = (),
    state_features: Sequence[str] = (STATE,),
    extra_features: Sequence[str] = (),
) -> EpisodeSource:
    """A LeRobot dataset directory (v3.0 or v2.1) through `rtvla.datasets`; `extra_features`
    are loaded too (e.g. auxiliary training targets) without being model inputs."""
    return LeRobotSource(root, cameras, state_features, extra_features)


@dataclass
class FutureWindows:
    """Windows `future_ticks` = E longer than H, for offset augmentation (VLASH): actions
    a[t : t+H+E] (normalized, masked past the episode end) and, per j < E, the state input
    with the robot state replaced by the commanded action a[t+j] (normalized as state)."""

    actions: torch.Tensor  # (B, H + E, D)
    mask: torch.Tensor  # (B, H + E) bool
    states: torch.Tensor  # (B, E, S)

    def to(self, device: torch.device | str) -> FutureWindows:
        return FutureWindows(self.actions.to(device), self.mask.to(device), self.states.to(device))


@dataclass
class TrainBatch:
    """What objectives see: the prefix inputs and the normalized target chunk with its mask."""

    prefix: PrefixInputs
    actions: torch.Tensor  # (B, H, D) normalized
    action_mask: torch.Tensor  # (B, H) bool, False past the episode end
    future: FutureWindows | None = None  # only when the sampler's future_ticks > 0
    aux_target: torch.Tensor | None = None  # (B, A) normalized, with auxiliary features

    @property
    def batch_size(self) -> int:
        return int(self.actions.shape[0])

    def to(self, device: torch.device | str) -> TrainBatch:
        return TrainBatch(
            self.prefix.to(device),
            self.actions.to(device),
            self.action_mask.to(device),
            None if self.future is None else self.future.to(device),
            None if self.aux_target is None else self.aux_target.to(device),
        )


@dataclass
class AuxStats:
    """Mean/std of the auxiliary features over the training frames; the std is floored
    (`MIN_STD`) so a near-constant value (an upright cube's quaternion) does not blow up."""

    mean: torch.Tensor
    std: torch.Tensor

    MIN_STD = 1e-2

    @classmethod
    def fit(cls, values: torch.Tensor) -> AuxStats:
        v = values.double()
        return cls(v.mean(0).float(), v.std(0, unbiased=False).clamp_min(cls.MIN_STD).float())

    def normalize(self, values: torch.Tensor) -> torch.Tensor:
        return (values - self.mean) / self.std


def auxiliary_values(
    episode: Mapping[str, Any], features: Sequence[str], target: str = "frame"
) -> np.ndarray:
    """(T, A) auxiliary targets of one episode: `features` concatenated per frame, or with
    `target` "episode_start" the first frame's values on every frame."""
    n = len(episode[features[0]])
    aux = np.concatenate(
        [np.asarray(episode[k], dtype=np.float32).reshape(n, -1) for k in features], axis=1
    )
    return np.repeat(aux[:1], n, axis=0) if target == "episode_start" else aux


def frame_stats(state: np.ndarray, action: np.ndarray) -> Normalizer:
    """Mean/std of these (training) frames, in float64, as a `Normalizer`."""
    s, a = np.asarray(state, dtype=np.float64), np.asarray(action, dtype=np.float64)
    return Normalizer(s.mean(0), s.std(0), a.mean(0), a.std(0))


class WindowSampler:
    """All (episode, frame) windows of some episodes, packed flat for fast gathering.

    With `normalizer=None` the normalization is fitted to these episodes' frames (use it for
    the training episodes, then pass `.normalizer` to the held-out ones). `fingerprint` hashes
    the raw frames, so a resumed run can tell whether it sees the same data.
    """

    future_ticks: int = 0  # > 0: batches carry `FutureWindows` (set by the trainer)

    def __init__(
        self,
        source: EpisodeSource,
        episodes: Sequence[int],
        config: FlowModelConfig,
        normalizer: Normalizer | None = None,
        state_features: Sequence[str] = (STATE,),
        aux_features: Sequence[str] = (),
        aux_stats: AuxStats | None = None,
        aux_target: str = "frame",
    ) -> None:
        """`aux_features`: per-frame targets of the auxiliary head (normalized with
        `aux_stats`, fitted to these frames when None); their total size is `config.aux_dim`.
        `aux_target` "episode_start" gives every frame its episode's first-frame value."""
        if aux_target not in ("frame", "episode_start"):
            raise ValueError(f"aux_target must be 'frame' or 'episode_start', got {aux_target!r}")
        self.aux_target = aux_target
        if not episodes:
            raise ValueError("WindowSampler needs at least one episode")
        self.config = config
        self.state_features = list(state_features)
        self.aux_features = list(aux_features)
        aux_parts: list[np.ndarray] = []
        self.tokenizer = ByteTokenizer(config.prompt_tokens)
        states, actions, images, prompt_ids, prompt_masks = (
            [],
            [],
            {c: [] for c in config.cameras},
            [],
            [],
        )
        starts, lengths = [], []
        offset = 0
        for i in episodes:
            ep = source.episode(i)
            absent = [k for k in self.state_features if k not in ep]
            if absent:
                raise ValueError(f"episode {i} lacks state features {absent} (has {sorted(ep)})")
            state = np.concatenate(
                [
                    np.asarray(ep[k], dtype=np.float32).reshape(len(ep[k]), -1)
                    for k in self.state_features
                ],
                axis=1,
            )
            action = np.asarray(ep[ACTION], dtype=np.float32)
            n = len(action)
            if n == 0:
                continue
            if state.shape[1] != config.state_dim or action.shape[1] != config.action_dim:
                raise ValueError(
                    f"episode {i}: state/action dims {state.shape[1]}/{action.shape[1]} do not "
                    f"match the model's {config.state_dim}/{config.action_dim}"
                )
            if self.aux_features:
                aux_parts.append(self._aux_of(ep, i))
            states.append(state)
            actions.append(action)
            for cam in config.cameras:
                key = IMAGE_PREFIX + cam
                if key not in ep:
                    have = sorted(k[len(IMAGE_PREFIX) :] for k in ep if k.startswith(IMAGE_PREFIX))
                    raise ValueError(f"episode {i} has no camera {cam!r} (has {have})")
                frames = torch.as_tensor(np.asarray(ep[key]))
                size = config.camera_size(cam)
                resized = [prepare_images(frames[j : j + 256], size) for j in range(0, n, 256)]
                images[cam].append(torch.cat(resized))
            ids, mask = self.tokenizer.encode(str(ep.get("task", "")))
            prompt_ids.append(np.repeat(ids[None], n, 0))
            prompt_masks.append(np.repeat(mask[None], n, 0))
            starts.append(offset)
            lengths.append(n)
            offset += n
        if not lengths:
            raise ValueError("every selected episode is empty")
        self.raw_state = torch.from_numpy(np.concatenate(states))
        self.raw_action = torch.from_numpy(np.concatenate(actions))
        # one camera at a time, each list freed as soon as it is joined: the peak is the frames
        # plus one camera's copy, not twice all frames (GBs for 128-px camera datasets)
        self.images = {}
        for cam in list(images):
            self.images[cam] = torch.cat(images.pop(cam))
        self.raw_aux = torch.from_numpy(np.concatenate(aux_parts)) if aux_parts else None
        self.aux_stats = None
        if self.raw_aux is not None:
            self.aux_stats = aux_stats if aux_stats is not None else AuxStats.fit(self.raw_aux)
            self.aux = self.aux_stats.normalize(self.raw_aux)
        self.prompt_ids = torch.from_numpy(np.concatenate(prompt_ids))
        self.prompt_mask = torch.from_numpy(np.concatenate(prompt_masks))
        self.fingerprint = self._fingerprint(lengths)
        self.set_normalizer(
            normalizer
            if normalizer is not None
            else frame_stats(self.raw_state.numpy(), self.raw_action.numpy())
        )
        frame_episode = np.concatenate([np.full(n, k) for k, n in enumerate(lengths)])
        self._frame_end = torch.from_numpy(
            np.asarray(starts)[frame_episode] + np.asarray(lengths)[frame_episode]
        )
        self.num_frames = offset
        self.episodes = list(episodes)

    def _aux_of(self, ep: Mapping[str, Any], index: int) -> np.ndarray:
        absent = [k for k in self.aux_features if k not in ep]
        if absent:
            raise ValueError(
                f"episode {index} lacks auxiliary features {absent} (has {sorted(ep)})"
            )
        aux = auxiliary_values(ep, self.aux_features, self.aux_target)
        if aux.shape[1] != self.config.aux_dim:
            raise ValueError(
                f"auxiliary features {self.aux_features} have {aux.shape[1]} values per frame, "
                f"model.aux_dim is {self.config.aux_dim}"
            )
        return aux

    def set_normalizer(self, normalizer: Normalizer) -> None:
        """Normalize the windows with `normalizer` (e.g. a resumed checkpoint's)."""
        self.normalizer = normalizer
        self.state = normalizer.state(self.raw_state)
        self.action = normalizer.action(self.raw_action)

    def _fingerprint(self, lengths: Sequence[int]) -> str:
        """A hash of the raw frames: states, actions, prompts, every 10th image."""
        h = hashlib.blake2b(digest_size=16)
        h.update(np.asarray(lengths, dtype=np.int64).tobytes())
        for t in (self.raw_state, self.raw_action, self.prompt_ids, self.prompt_mask):
            h.update(np.ascontiguousarray(t.numpy()).tobytes())
        if self.raw_aux is not None:
            h.update(np.ascontiguousarray(self.raw_aux.numpy()).tobytes())
        for cam in sorted(self.images):
            h.update(cam.encode())
            h.update(np.ascontiguousarray(self.images[cam][::10].numpy()).tobytes())
        return h.hexdigest()

    def __len__(self) -> int:
        return self.num_frames

    def batch(self, frames: torch.Tensor) -> TrainBatch:
        """The windows starting at these flat frame indices."""
        h = self.config.horizon
        idx = frames.view(-1, 1) + torch.arange(h).view(1, -1)
        end = self._frame_end[frames].view(-1, 1)
        valid = idx < end
        idx = torch.minimum(idx, end - 1)
        prefix = PrefixInputs(
            state=self.state[frames],
            prompt_ids=self.prompt_ids[frames],
            prompt_mask=self.prompt_mask[frames],
            images={c: v[frames] for c, v in self.images.items()},
        )
        batch = TrainBatch(prefix, self.action[idx], valid)
        if self.raw_aux is not None:
            batch.aux_target = self.aux[frames]
        if self.future_ticks:
            batch.future = self.future_windows(frames)
        return batch

    def future_windows(self, frames: torch.Tensor) -> FutureWindows:
        """The longer windows of `FutureWindows` (the robot state must be the first
        `action_dim` values of the state input: observation.state first, same units)."""
        e, h, dim = self.future_ticks, self.config.horizon, self.config.action_dim
        if self.state_features[0] != STATE:
            raise ValueError(f"future windows need {STATE} first in {self.state_features}")
        end = self._frame_end[frames].view(-1, 1)
        idx = frames.view(-1, 1) + torch.arange(h + e).view(1, -1)
        valid = idx < end
        actions = self.action[torch.minimum(idx, end - 1)]
        n = self.normalizer
        commanded = n.unaction(actions[:, :e])
        states = self.state[frames].unsqueeze(1).repeat(1, e, 1)
        states[..., :dim] = (commanded - n.state_mean[:dim]) / n.state_std[:dim]
        return FutureWindows(actions, valid, states)

    def sample(self, batch_size: int, generator: torch.Generator) -> TrainBatch:
        return self.batch(torch.randint(0, self.num_frames, (batch_size,), generator=generator))

    def fixed_batches(self, max_windows: int, batch_size: int) -> list[TrainBatch]:
        """Evenly spaced windows, the same every time (for a comparable validation loss)."""
        count = min(max_windows, self.num_frames)
        frames = torch.linspace(0, self.num_frames - 1, count).round().long()
        return [self.batch(frames[i : i + batch_size]) for i in range(0, count, batch_size)]


def by_condition(indices: Sequence[int], conditions: Sequence[str]) -> dict[str, list[int]]:
    """Episode indices grouped by task condition, each group in index order."""
    groups: dict[str, list[int]] = {}
    for i, cond in sorted(zip((int(i) for i in indices), conditions, strict=True)):
        groups.setdefault(str(cond), []).append(i)
    return groups


def split_episodes(
    indices: Sequence[int], conditions: Sequence[str], val_episodes: int | None
) -> tuple[list[int], list[int]]:
    """Hold out the latest episodes of every condition, in turn (latest condition first), and
    train on the rest: on episodes that cycle through the conditions this is the last
    `val_episodes` episodes. `None`: one per condition, at least two.

    `indices` are episode indices (not positions); `conditions` the task condition of each.
    """
    indices = [int(i) for i in indices]
    if not indices:
        raise ValueError("the dataset has no episodes")
    if len(conditions) != len(indices):
        raise ValueError(f"{len(conditions)} conditions for {len(indices)} episodes")
    groups = by_condition(indices, conditions)
    if val_episodes is None:
        val_episodes = max(2, len(groups))
    if val_episodes >= len(indices):
        raise ValueError(
            f"val_episodes={val_episodes} leaves no training episodes out of {len(indices)}"
        )
    order = sorted(groups, key=lambda c: groups[c][-1], reverse=True)
    # latest first, condition by condition; each condition's first episode only at the end
    priority = [
        groups[c][-1 - depth]
        for depth in range(max(len(g) for g in groups.values()) - 1)
        for c in order
        if len(groups[c]) > depth + 1
    ] + [groups[c][0] for c in order]
    val = priority[:val_episodes]
    held = set(val)
    return [i for i in sorted(indices) if i not in held], sorted(val)


def first_episodes(indices: Sequence[int], conditions: Sequence[str], count: int) -> list[int]:
    """The first `count` episodes, taking the earliest of each condition in turn, so a subset
    keeps the conditions balanced however the episodes were ordered when recorded."""
    if count > len(indices):
        raise ValueError(
            f"dataset.train_episodes={count} but only {len(indices)} episodes are left for "
            "training after the held-out ones"
        )
    groups = by_condition(indices, conditions)  # in order of each condition's first episode
    taken = [
        group[depth]
        for depth in range(max(len(g) for g in groups.values()))
        for group in groups.values()
        if depth < len(group)
    ]
    return sorted(taken[:count])


def conditions_of(source: EpisodeSource, indices: Sequence[int]) -> list[str]:
    return [episode_condition(source, i) for i in indices]
