"""Where a policy's gripper is when it first closes, relative to the object, against the expert.

Runs the scripted expert (no jitter) and then the checkpoint on the same scenes of one
condition (MuJoCo, virtual time, latency off, synchronous chunks of `--execute` actions,
Euler-10) and prints, per episode and arm, the time the gripper command first falls below
0.5 after opening and the gripper link's offset from the (first) object then, in cm. The
expert's offset is what a grasp looks like; a policy's difference from it says whether a
failure is a wrong place (lateral x/y), a wrong height, or a wrong moment.

    python benchmarks/grasp_offsets.py --checkpoint checkpoints/default/transfer_cube_cameras.pt
    python benchmarks/grasp_offsets.py --task insertion --condition default \
        --checkpoint checkpoints/default/insertion_cameras.pt
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from rtvla.core.types import PolicyRequest, RequestPlan
from rtvla.interfaces.policy import PolicySpec
from rtvla.policies.flow import FlowParams, FlowPolicy
from rtvla.robots.mujoco_aloha.driver import MujocoAlohaParams, MujocoAlohaRobot
from rtvla.robots.mujoco_aloha.rollout import ExpertController, run_episodes

CAMERAS = ("top", "left_wrist", "right_wrist")


class GripperProbe:
    """Wraps a controller and records, per step, its action, both gripper links' positions
    and the objects' positions (privileged extras: for the analysis only, never an input)."""

    def __init__(self, robot: MujocoAlohaRobot, inner) -> None:
        self.robot, self.inner, self.log = robot, inner, []

    def start_episode(self) -> None:
        self.log = []
        if hasattr(self.inner, "start_episode"):
            self.inner.start_episode()

    def __call__(self, t: float, obs) -> np.ndarray:
        action = np.asarray(self.inner(t, obs))
        data, layout = self.robot.core.data, self.robot.core.layout
        grippers = np.array([data.xpos[b] for b in layout.gripper_body])
        self.log.append((t, action.copy(), grippers, obs.extras["object_poses"][:, :3].copy()))
        return action


class ChunkController:
    """Synchronous chunks from a flow checkpoint: infer, execute `execute` actions, repeat."""

    def __init__(self, checkpoint: str, execute: int) -> None:
        spec = PolicySpec(action_dim=14, state_dim=14, control_period=0.02, cameras=CAMERAS)
        self.policy = FlowPolicy(FlowParams(checkpoint=checkpoint), spec, None)
        self.execute, self.queue, self.calls = execute, [], 0

    def start_episode(self) -> None:
        self.queue = []

    def __call__(self, t: float, obs) -> np.ndarray:
        if not self.queue:
            self.calls += 1
            request = PolicyRequest(
                request_id=self.calls,
                state=obs.state,
                images=obs.images,
                prompt=obs.prompt,
                plan=RequestPlan(delay=0, horizon=self.policy.config.horizon),
                noise_seed=self.calls,
            )
            self.queue = list(self.policy.infer(request).actions[: self.execute])
        return self.queue.pop(0)


def first_close(log: list, arm: int) -> tuple[float, np.ndarray] | None:
    """(time, gripper - object offset in cm) when the arm's gripper first closes after opening."""
    grip = np.array([row[1][7 * arm + 6] for row in log])
    opened = np.flatnonzero(grip > 0.9)
    if not len(opened):
        return None
    closing = np.flatnonzero(grip[opened[0] :] < 0.5)
    if not len(closing):
        return None
    k = opened[0] + closing[0]
    t, _, grippers, objects = log[k]
    return t, 100 * (grippers[arm] - objects[0])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--task", default="transfer_cube")
    p.add_argument("--condition", default="medium_red")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--seed", type=int, default=1000)
    p.add_argument("--execute", type=int, default=25, help="actions executed per chunk")
    args = p.parse_args()
    torch.set_num_threads(1)
    off = {"kind": "off"}
    params = MujocoAlohaParams(
        task=args.task,
        conditions=[args.condition],
        time_limit_s=10,
        cameras=list(CAMERAS),
        width=128,
        height=128,
        fps=30,
        privileged=True,  # the probe reads the object poses; the policy never does
        latency={"camera_offset": off, "camera_readout": off, "proprio": off, "command": off},
    )
    seeds = list(range(args.seed, args.seed + args.episodes))
    controllers = {
        "expert": lambda robot: ExpertController(robot, jitter=False),
        "policy": lambda robot: ChunkController(args.checkpoint, args.execute),
    }
    print(f"{args.task} {args.condition}, seeds {seeds[0]}..{seeds[-1]}, {args.checkpoint}")
    print("who     seed  success  left: t, offset x y z (cm)        right: t, offset x y z (cm)")
    for who, make in controllers.items():
        probes: list[GripperProbe] = []

        def factory(robot, make=make, probes=probes):
            probes.append(GripperProbe(robot, make(robot)))
            return probes[-1]

        for ep in run_episodes(params, seeds, factory, keep_images=False):
            cells = []
            for arm in range(2):
                found = first_close(probes[-1].log, arm)
                if found is None:
                    cells.append("never closes")
                    continue
                t, (x, y, z) = found
                cells.append(f"{t:5.2f} s  {x:6.1f} {y:6.1f} {z:6.1f}")
            print(f"{who:<7} {ep.seed:<5} {ep.success!s:<8} {cells[0]:<34} {cells[1]}")


if __name__ == "__main__":
    main()
