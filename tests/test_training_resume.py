"""Training correctness: honest resume, training-only stats, the split, best.pt, provenance."""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from rtvla.datasets import LeRobotDataset, LeRobotWriter
from rtvla.model.checkpoint import CheckpointError, git_revision, load_checkpoint, save_checkpoint
from rtvla.model.normalize import Normalizer
from rtvla.training.config import TrainConfig
from rtvla.training.data import (
    InMemoryEpisodes,
    first_episodes,
    open_dataset,
    split_episodes,
)
from rtvla.training.synthetic import generate_episodes
from rtvla.training.trainer import Trainer
from tests.flow_util import one_torch_thread, tiny_config  # noqa: F401


def config(out, steps=6, **extra) -> TrainConfig:
    raw = {
        "out_dir": str(out),
        "steps": steps,
        "batch_size": 4,
        "dataset": {
            "kind": "generated",
            "generated": {"episodes": 4, "length": 30},
            "val_episodes": 1,
        },
        "model": tiny_config().model_dump(),
        "objective": {"name": "two_stage"},
        "optimizer": {"lr": 1e-3, "warmup_steps": 2},
        "validation": {"every": 2, "windows": 8},
        "checkpoint_every": 2,
        "log_every": 1,
        "progress": False,
    }
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(raw.get(key), dict):
            raw[key] = {**raw[key], **value}
        else:
            raw[key] = value
    return TrainConfig.model_validate(raw)


def offset_episodes(n: int, length: int = 30, conditions=("a",)) -> InMemoryEpisodes:
    """Episode e's values are all about 10 * e: train and held-out stats differ plainly."""
    rng = np.random.default_rng(0)
    eps = []
    for e in range(n):
        a = (10.0 * e + rng.normal(0, 1, (length, 4))).astype(np.float32)
        eps.append(
            {
                "observation.state": a + 1,
                "action": a,
                "timestamp": np.arange(length, dtype=np.float32) / 50,
                "task": "move",
                "condition": conditions[e % len(conditions)],
            }
        )
    return InMemoryEpisodes(eps, fps=50)


# ---- resume ---------------------------------------------------------------------------


def test_resume_refuses_run_changing_keys_and_names_them(tmp_path):
    Trainer(config(tmp_path / "a")).run(steps=2)
    last = tmp_path / "a" / "last.pt"
    changed = config(
        tmp_path / "a",
        steps=8,
        seed=1,
        batch_size=8,
        objective={"name": "flow_matching"},
        optimizer={"lr": 2e-3},
        dataset={"val_episodes": 2},
    )
    with pytest.raises(CheckpointError) as err:
        Trainer(changed, resume=last)
    message = str(err.value)
    for key in (
        "steps: 6 != 8",
        "seed: 0 != 1",
        "batch_size: 4 != 8",
        "objective.name: 'two_stage' != 'flow_matching'",
        "optimizer.lr",
        "dataset.val_episodes: 1 != 2",
    ):
        assert key in message, message
    assert "--fine-tune" in message
    # where and how it runs may change: not the run itself
    moved = tmp_path / "moved"
    shutil.copytree(tmp_path / "a", moved)
    same = config(moved, name="other", log_every=5, checkpoint_every=4, validation={"samplers": []})
    assert Trainer(same, resume=moved / "last.pt").step == 2
    # deliberate fine-tuning goes on with the new config
    assert Trainer(changed, resume=last, fine_tune=True).step == 2


def test_resume_refuses_new_data_and_fine_tune_recomputes_its_stats(tmp_path):
    Trainer(config(tmp_path), source=offset_episodes(4)).run(steps=2)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    other = offset_episodes(5)
    with pytest.raises(CheckpointError, match="training data changed"):
        Trainer(config(tmp_path), source=other, resume=tmp_path / "last.pt")
    tuned = Trainer(config(tmp_path), source=other, resume=tmp_path / "last.pt", fine_tune=True)
    train_frames = np.concatenate([other.episode(i)["action"] for i in tuned.train_data.episodes])
    np.testing.assert_allclose(tuned.normalizer.action_mean, train_frames.mean(0), rtol=1e-5)
    assert not torch.allclose(tuned.normalizer.action_mean, ckpt.normalizer.action_mean)
    assert tuned.train_data.normalizer is tuned.normalizer


def test_resumed_windows_use_the_checkpoints_normalizer(tmp_path):
    """The weights were trained in the checkpoint's normalized space: the resumed windows must
    be in it too, and every later checkpoint must decode a training frame to its raw value."""
    source = offset_episodes(4)
    Trainer(config(tmp_path), source=source).run(steps=2)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    # e.g. a checkpoint whose stats came from another computation (stats.json of all episodes)
    ckpt.normalizer = Normalizer(
        ckpt.normalizer.state_mean + 3.0,
        ckpt.normalizer.state_std * 2,
        ckpt.normalizer.action_mean - 2.0,
        ckpt.normalizer.action_std * 3,
    )
    save_checkpoint(tmp_path / "last.pt", ckpt)
    resumed = Trainer(config(tmp_path), source=source, resume=tmp_path / "last.pt")
    resumed.run()
    saved = load_checkpoint(tmp_path / "last.pt").normalizer
    torch.testing.assert_close(saved.action_mean, ckpt.normalizer.action_mean)
    data = resumed.train_data
    raw_action = np.concatenate([source.episode(i)["action"] for i in data.episodes])
    raw_state = np.concatenate([source.episode(i)["observation.state"] for i in data.episodes])
    torch.testing.assert_close(
        saved.unaction(data.action), torch.from_numpy(raw_action), atol=1e-4, rtol=0
    )
    torch.testing.assert_close(saved.state(torch.from_numpy(raw_state)), data.state)


def test_resume_continues_exactly_and_best_pt_and_metrics_do_not_depend_on_the_parts(tmp_path):
    straight = Trainer(config(tmp_path / "a", validation={"every": 3}))
    straight.run()
    part = config(tmp_path / "b", validation={"every": 3})
    first = Trainer(part)
    first.run(steps=2)  # a partial run's end (step 2) is no validation point
    shutil.copy(tmp_path / "b" / "last.pt", tmp_path / "early.pt")
    first.run(steps=4)  # then "crashes" after step 4; resumed from step 2 it redoes 3 and 4
    Trainer(part, resume=tmp_path / "early.pt").run()

    def records(run):
        lines = (tmp_path / run / "metrics.jsonl").read_text().splitlines()
        return [{k: v for k, v in json.loads(x).items() if k != "steps_per_s"} for x in lines]

    a, b = records("a"), records("b")
    assert [r["step"] for r in b] == [r["step"] for r in a]  # each step logged once
    assert a == b
    best_a, best_b = (
        load_checkpoint(tmp_path / "a" / "best.pt"),
        load_checkpoint(tmp_path / "b" / "best.pt"),
    )
    assert best_a.step == best_b.step and best_a.step in (3, 6)
    timing = {"steps_per_s"}
    assert {k: v for k, v in best_a.metrics.items() if k not in timing} == {
        k: v for k, v in best_b.metrics.items() if k not in timing
    }
    for name, value in best_a.model_state.items():
        assert torch.equal(value, best_b.model_state[name]), name


# ---- stats and split ------------------------------------------------------------------


def test_normalizer_comes_from_the_training_episodes_only(tmp_path):
    source = offset_episodes(5)
    trainer = Trainer(config(tmp_path), source=source)
    train = np.concatenate([source.episode(i)["action"] for i in trainer.train_data.episodes])
    everything = np.concatenate([source.episode(i)["action"] for i in range(5)])
    np.testing.assert_allclose(trainer.normalizer.action_mean, train.mean(0), rtol=1e-5)
    np.testing.assert_allclose(trainer.normalizer.action_std, train.std(0), rtol=1e-5)
    assert abs(train.mean() - everything.mean()) > 4  # the held-out episode would shift it
    ckpt = trainer.checkpoint()
    assert ckpt.held_out_episodes == [4]


def write_dataset(root, source, conditions=None) -> None:
    writer = LeRobotWriter(
        root,
        fps=50,
        robot_type="test",
        features={"observation.state": (4,), "action": (4,)},
    )
    for i in range(source.num_episodes):
        ep = source.episode(i)
        writer.add_episode(
            {k: ep[k] for k in ("observation.state", "action", "timestamp")},
            task=ep["task"],
            metadata={"condition": conditions[i]} if conditions else None,
        )
    writer.finalize()


def test_split_uses_episode_indices_of_a_dataset_not_starting_at_0(tmp_path):
    """After LeRobot's delete_episodes a dataset's indices can start anywhere."""
    root = tmp_path / "ds"
    write_dataset(root, generate_episodes(5, length=20, dim=4))
    for path in (root / "meta" / "episodes").glob("*/*.parquet"):
        table = pq.read_table(path)
        keep = [i for i, e in enumerate(table["episode_index"].to_pylist()) if e != 0]
        pq.write_table(table.take(keep), path)
    assert LeRobotDataset(root).episode_indices == [1, 2, 3, 4]
    cfg = config(tmp_path / "out", dataset={"kind": "lerobot", "root": str(root)})
    trainer = Trainer(cfg)
    assert trainer.train_data.episodes == [1, 2, 3] and trainer.held_out_episodes == [4]
    trainer.run(steps=1)


def test_default_split_holds_out_every_condition(tmp_path):
    conditions = ["small_purple", "large_pink", "medium_red"] * 2
    root = tmp_path / "ds"
    write_dataset(root, generate_episodes(6, length=20, dim=4), conditions)
    cfg = config(
        tmp_path / "out", dataset={"kind": "lerobot", "root": str(root), "val_episodes": None}
    )
    trainer = Trainer(cfg)
    held = trainer.held_out_episodes
    assert sorted(conditions[i] for i in held) == sorted(set(conditions)), held
    assert trainer.train_data.episodes == [0, 1, 2]
    source = open_dataset(str(root))
    assert [source.episode_meta(i)["condition"] for i in held] == conditions[3:]


def test_split_takes_the_latest_of_each_condition_in_turn():
    cycled = ["a", "b", "c"] * 4
    assert split_episodes(range(12), cycled, 5) == (list(range(7)), list(range(7, 12)))
    assert split_episodes(range(12), cycled, None)[1] == [9, 10, 11]
    blocks = ["a"] * 4 + ["b"] * 4  # grouped, not cycled: still both conditions held out
    assert split_episodes(range(10, 18), blocks, 2) == ([10, 11, 12, 14, 15, 16], [13, 17])
    # each condition keeps a training episode as long as it can
    assert split_episodes(range(4), ["a", "b", "b", "b"], 3) == ([0], [1, 2, 3])
    with pytest.raises(ValueError, match="leaves no training episodes"):
        split_episodes(range(3), ["a", "b", "c"], None)


def test_train_episodes_takes_the_earliest_of_each_condition_in_turn():
    blocks = ["a"] * 4 + ["b"] * 4  # grouped, not cycled: a subset still has both
    assert first_episodes(range(8), blocks, 3) == [0, 1, 4]
    assert first_episodes(range(6), ["a", "b", "c"] * 2, 4) == [0, 1, 2, 3]
    assert first_episodes(range(3), ["a", "b", "c"], 3) == [0, 1, 2]
    with pytest.raises(ValueError, match="train_episodes=4 but only 3"):
        first_episodes(range(3), ["a", "b", "c"], 4)


def test_train_episodes_shrinks_the_training_set_and_keeps_the_held_out_one(tmp_path):
    root = tmp_path / "data"
    conditions = ["a", "b", "c"] * 3
    write_dataset(root, generate_episodes(9, length=20, dim=4), conditions)
    dataset = {"kind": "lerobot", "root": str(root), "val_episodes": 3}
    full = Trainer(config(tmp_path / "full", dataset=dataset))
    subset = Trainer(config(tmp_path / "subset", dataset={**dataset, "train_episodes": 2}))
    assert full.train_data.episodes == list(range(6))
    assert subset.train_data.episodes == [0, 1]
    assert subset.held_out_episodes == full.held_out_episodes == [6, 7, 8]
    assert subset.data_fingerprint != full.data_fingerprint


# ---- provenance and clear errors ----------------------------------------------------------


def git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True)


def test_git_revision_identifies_uncommitted_code(tmp_path):
    repo = tmp_path / "repo"
    repo.mkdir()
    git(repo, "init", "-q")
    git(repo, "config", "user.email", "t@example.com")
    git(repo, "config", "user.name", "t")
    (repo / "code.py").write_text("x = 1\n")
    git(repo, "add", "code.py")
    git(repo, "commit", "-qm", "first")
    clean = git_revision(repo)
    assert clean is not None and len(clean) == 40
    (repo / "code.py").write_text("x = 2\n")
    two = git_revision(repo)
    assert two.startswith(clean + "+diff.") and "dirty" not in two
    assert git_revision(repo) == two  # the same code, the same revision
    (repo / "code.py").write_text("x = 3\n")
    three = git_revision(repo)
    assert three != two and three.startswith(clean + "+diff.")
    (repo / "code.py").write_text("x = 1\n")
    assert git_revision(repo) == clean
    (repo / "new.py").write_text("y = 1\n")  # untracked code counts too
    assert git_revision(repo).startswith(clean + "+diff.")


def test_a_file_that_is_not_an_rtvla_checkpoint_is_named_and_described(tmp_path):
    pickled = tmp_path / "model.pt"
    torch.save(torch.nn.Linear(2, 2), pickled)
    with pytest.raises(CheckpointError) as err:
        load_checkpoint(pickled)
    message = str(err.value)
    assert str(pickled) in message and "not an rtvla checkpoint" in message
    assert "weights_only" not in message and "pickled model" in message
    bare = tmp_path / "state.pt"
    torch.save(torch.nn.Linear(2, 2).state_dict(), bare)
    with pytest.raises(CheckpointError, match=r"state\.pt: not an rtvla .*bare state dict of 2"):
        load_checkpoint(bare)
