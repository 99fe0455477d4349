"""`rtvla collect CONFIG --episodes N --out DIR`: record scripted-expert demonstrations.

The config is a run config with robot `mujoco_aloha` (its task, conditions, cameras and
latency chain, typically off for demonstrations) and policy `expert`. Episodes run in virtual
time at `rates.publish_hz`, each recording per tick the observed state, the commanded action,
the images and the episode time, until the scripted motion ends or success plus `--tail`
seconds, whichever is later. Failed demonstrations
are dropped and counted; attempts continue until N are kept (at most 2N attempts). Episode i
of the dataset uses condition i mod n, so conditions stay balanced. `--overwrite` replaces an
existing dataset, `--resume` appends N episodes to it (seeds continue after its largest),
`--codec h264|av1` picks the camera codec. With `privileged: true`
the object poses the robot reports each tick (position + quaternion per object, flattened) are
recorded too, as LeRobot's `observation.environment_state`.

`--dry-run` writes nothing: it runs N seeds per condition state-only and prints the expert's
success rate per task and condition (with 95% Wilson intervals and completion times).

`policy.params.variants: multimodal` draws one of the task's two expert modes per episode from
its seed (robots/mujoco_aloha/modes.py; `policy.params.mode` forces one, to measure it); each
episode's `mode` (its index; no columns for the default expert) and `mode_name` go to the dataset's
per-episode metadata, and the dry run adds a row per mode.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from rtvla import logs
from rtvla.cli.common import ConfigError, add_config_args, fail, load
from rtvla.evaluation.success import wilson
from rtvla.interfaces.base import ParamsError, validate_params


def add_parser(sub) -> None:
    p = sub.add_parser("collect", help="record scripted-expert demonstrations (LeRobot v3.0)")
    add_config_args(p)
    p.add_argument("--episodes", type=int, required=True, metavar="N", help="demos to keep")
    p.add_argument("--out", type=Path, metavar="DIR", help="dataset directory")
    p.add_argument("--dry-run", action="store_true", help="measure expert success, write nothing")
    p.add_argument("--seed", type=int, help="first episode seed (default: the config's seed)")
    p.add_argument("--tail", type=float, default=1.0, metavar="S", help="record S after success")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true", help="replace an existing dataset")
    mode.add_argument(
        "--resume",
        action="store_true",
        help="append episodes to an existing dataset (same robot config; its seeds continue "
        "after the ones it holds)",
    )
    p.add_argument(
        "--codec",
        choices=("h264", "av1"),
        help="camera video codec (default h264; with --resume, the dataset's)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


def _setup(args: argparse.Namespace):
    config = load(args)
    if config.robot.name != "mujoco_aloha":
        raise ConfigError(f"collect needs robot mujoco_aloha, the config has {config.robot.name!r}")
    if config.policy.name != "expert":
        raise ConfigError(
            f"collect records the scripted expert: set policy.name to 'expert' "
            f"(the config has {config.policy.name!r})"
        )
    from rtvla.policies.expert import ExpertPolicy
    from rtvla.robots.mujoco_aloha import MujocoAlohaRobot

    params = validate_params(MujocoAlohaRobot, config.robot.params, "robot.params")
    expert = validate_params(ExpertPolicy, config.policy.params, "policy.params")
    if expert.task != params.task:
        raise ConfigError(f"policy.params.task {expert.task!r} != robot task {params.task!r}")
    _mode_of(params, expert, 0)  # a bad variant set or forced mode fails here, named
    hz = config.rates.publish_hz
    if not float(hz).is_integer():
        raise ConfigError(f"rates.publish_hz must be a whole number of frames per second: {hz}")
    return config, params, expert, int(hz)


def handle(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        return fail("--episodes must be at least 1")
    if not args.dry_run and args.out is None:
        return fail("--out DIR is required (or use --dry-run)")
    try:
        config, params, expert, hz = _setup(args)
    except (ConfigError, ParamsError, ValueError) as exc:
        return fail(str(exc))
    logs.configure(config.log.format, "warning")
    seed0 = config.seed if args.seed is None else args.seed
    if args.dry_run:
        return dry_run(params, expert, hz, args.episodes, seed0, not args.no_progress)
    return record(args, params, expert, hz, seed0)


def _expert_controller(robot, expert):
    """The scripted expert with the policy params' jitter and variant set."""
    from rtvla.robots.mujoco_aloha.rollout import ExpertController

    return ExpertController(robot, jitter=expert.jitter, variants=expert.variants, mode=expert.mode)


def _controller(expert):
    return lambda robot: _expert_controller(robot, expert)


def _mode_of(params, expert, seed: int) -> int | None:
    from rtvla.robots.mujoco_aloha.modes import choose_mode

    return choose_mode(expert.variants, params.task, seed, expert.mode)


def dry_run(params, expert, hz: int, n: int, seed0: int, progress: bool) -> int:
    from tqdm import tqdm

    from rtvla.robots.mujoco_aloha.rollout import run_episodes
    from rtvla.robots.mujoco_aloha.tasks import get_task

    task = get_task(params.task)
    conditions = list(params.conditions or task.conditions)
    from rtvla.robots.mujoco_aloha.modes import mode_name

    rows = []
    by_mode: dict[str, list[bool]] = {}
    start = time.perf_counter()
    for cond in conditions:
        p = params.model_copy(update={"conditions": [cond], "cameras": []})
        seeds = list(range(seed0, seed0 + n))
        eps = run_episodes(p, seeds, _controller(expert), hz=hz, tail_s=0.0, keep_images=False)
        ok, times = 0, []
        for ep in tqdm(eps, total=n, desc=f"{task.name}/{cond}", disable=not progress):
            ok += ep.success
            name = mode_name(task.name, _mode_of(params, expert, ep.seed))
            by_mode.setdefault(name, []).append(bool(ep.success))
            if ep.success:
                times.append(ep.elapsed_s)
        rows.append((cond, ok, n, wilson(ok, n), float(np.mean(times)) if times else None))
    wall = time.perf_counter() - start
    print(f"expert success, task {task.name}, seeds {seed0}..{seed0 + n - 1} (dry run, state only)")
    print(f"  {'condition':<14} {'success':>9} {'rate':>6}  {'95% CI':>13}  {'mean time':>9}")
    for cond, ok, total, (lo, hi), t in rows:
        t_s = "-" if t is None else f"{t:.2f} s"
        print(f"  {cond:<14} {ok:>4}/{total:<4} {ok / total:>6.1%}  [{lo:.3f}, {hi:.3f}]  {t_s:>9}")
    if expert.variants != "default":
        for name, oks in sorted(by_mode.items()):
            ok, total = sum(oks), len(oks)
            lo, hi = wilson(ok, total)
            label = f"mode {name}"
            print(f"  {label:<18} {ok:>4}/{total:<4} {ok / total:>6.1%}  [{lo:.3f}, {hi:.3f}]")
    print(f"  {sum(r[2] for r in rows)} episodes in {wall:.1f} s wall")
    return 0


ENV_STATE = "observation.environment_state"


class PoseRecorder:
    """Wraps a controller to keep the privileged object poses of every observation it sees
    (one call per recorded tick, so they line up with the recorded states)."""

    def __init__(self, controller) -> None:
        self.controller = controller
        self.poses: list[np.ndarray] = []

    def start_episode(self) -> None:
        self.poses = []
        self.controller.start_episode()

    @property
    def duration(self) -> float:
        return self.controller.duration

    def __call__(self, t: float, obs) -> np.ndarray:
        if "object_poses" not in obs.extras:
            raise ValueError("recording object poses needs robot.params.privileged: true")
        self.poses.append(np.asarray(obs.extras["object_poses"], dtype=np.float64).reshape(-1))
        return self.controller(t, obs)


def _mode_metadata(task: str, mode: int | None, mode_name) -> dict:
    """The episode's expert mode columns; none for the default expert, so datasets recorded
    with it keep exactly their old metadata."""
    if mode is None:
        return {}
    return {"mode": int(mode), "mode_name": mode_name(task, mode)}


def _next_seed(root: Path) -> int:
    """One past the largest episode seed a dataset records (0 if none): appended episodes
    never repeat a scene."""
    from rtvla.datasets import LeRobotDataset

    ds = LeRobotDataset(root)
    seeds = [ds.episode_meta(i).get("seed") for i in ds.episode_indices]
    return max((int(s) + 1 for s in seeds if s is not None), default=0)


def record(args: argparse.Namespace, params, expert_params, hz: int, seed0: int) -> int:
    from tqdm import tqdm

    from rtvla.clock.virtual import VirtualClock
    from rtvla.datasets import LeRobotWriter
    from rtvla.interfaces.robot import RobotContext
    from rtvla.robots.mujoco_aloha import MujocoAlohaRobot
    from rtvla.robots.mujoco_aloha.modes import mode_name
    from rtvla.robots.mujoco_aloha.rollout import record_episode
    from rtvla.robots.mujoco_aloha.tasks import get_task

    features = {"observation.state": (14,), "action": (14,)}
    if params.privileged:
        features[ENV_STATE] = (7 * len(get_task(params.task).objects),)
    try:
        writer = LeRobotWriter(
            args.out,
            fps=hz,
            robot_type="aloha",
            features=features,
            cameras=list(params.cameras),
            image_shape=(params.height, params.width, 3) if params.cameras else None,
            video={"codec": args.codec} if args.codec else None,
            overwrite=args.overwrite,
            resume=args.resume,
        )
    except (FileExistsError, FileNotFoundError, ValueError) as exc:
        return fail(str(exc))
    if args.resume:
        seed0 = max(seed0, _next_seed(args.out))
        print(f"resuming {args.out}: {writer.resumed_episodes} episodes, new seeds from {seed0}")
    clock = VirtualClock()
    robot = MujocoAlohaRobot(params, RobotContext(clock, seed0))
    controller = expert = _expert_controller(robot, expert_params)
    if params.privileged:
        expert = PoseRecorder(expert)
    kept, failed, attempt = 0, 0, 0
    bar = tqdm(total=args.episodes, desc="collect", unit="demo", disable=args.no_progress)
    try:
        while kept < args.episodes and attempt < 2 * args.episodes:
            seed = seed0 + attempt
            attempt += 1

            # the dataset's next episode index picks the condition (i mod n), resumed or not
            async def one(index: int = writer.num_episodes, seed: int = seed):
                return await record_episode(
                    robot, expert, index, seed, hz, args.tail, full_motion=True
                )

            ep = clock.run(one)
            if not ep.success:
                failed += 1
                bar.set_postfix(failed=failed)
                continue
            frames = {
                "observation.state": ep.states.astype(np.float32),
                "action": ep.actions.astype(np.float32),
                "timestamp": ep.timestamps.astype(np.float32),
            }
            if params.privileged:
                frames[ENV_STATE] = np.stack(expert.poses).astype(np.float32)
            for name, images in ep.images.items():
                frames[f"observation.images.{name}"] = images
            writer.add_episode(
                frames,
                task=ep.prompt,
                metadata={
                    "success": True,
                    "seed": ep.seed,
                    "condition": ep.condition,
                    "completion_s": float(ep.elapsed_s),
                    **_mode_metadata(params.task, controller.mode, mode_name),
                },
            )
            kept += 1
            bar.update(1)
        writer.finalize()
    finally:
        bar.close()
        clock.run(robot.stop)
    print(
        f"collected {kept} demonstrations ({failed} failed and dropped, {attempt} attempts) "
        f"at {hz} Hz into {args.out}"
    )
    return 0 if kept == args.episodes else 1
