"""The scripted expert as a policy backend: proves robot + task + success detection end to end.

It needs the MuJoCo robot's privileged observations (`robot.params.privileged: true`): the
initial object poses, the episode seed and condition (to plan the same demonstration
`rtvla collect` records) and the episode time of the observation (to index the plan). The
chunk for an observation stamped at episode time t holds the plan's actions for the ticks
after t,
on the tick grid (their due times, from the request's `start_offset_s`).
"""

from __future__ import annotations

import time
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from rtvla.core.types import PolicyReply, PolicyRequest
from rtvla.interfaces.policy import PolicyBackend, PolicySpec
from rtvla.interfaces.sampler import Sampler
from rtvla.robots.mujoco_aloha.experts import ExpertPlan, ExpertPlanner, expert_rng
from rtvla.robots.mujoco_aloha.modes import choose_mode
from rtvla.robots.mujoco_aloha.tasks import get_task

REQUIRED_EXTRAS = ("object_init", "episode_time", "episode_seed", "condition_index")


class ExpertParams(BaseModel):
    model_config = ConfigDict(extra="forbid")

    task: Literal["transfer_cube", "insertion"] = "transfer_cube"
    horizon: int = Field(50, ge=1)
    jitter: bool = Field(True, description="the same small randomization as `rtvla collect`")
    variants: Literal["default", "multimodal"] = Field(
        "default", description="'multimodal': a mode per episode from its seed (modes.py)"
    )
    mode: int | None = Field(None, ge=0, description="force one multimodal mode (to measure it)")


class ExpertPolicy(PolicyBackend):
    Params = ExpertParams

    def __init__(self, params: ExpertParams, spec: PolicySpec, sampler: Sampler | None) -> None:
        super().__init__(params, spec, sampler)
        if spec.action_dim != 14:
            raise ValueError(f"the expert drives the 14-D ALOHA robot, not {spec.action_dim}-D")
        self.task = get_task(params.task)
        choose_mode(params.variants, self.task.name, 0, params.mode)  # a bad setting fails now
        self._planners: dict[str, ExpertPlanner] = {}
        self._plans: dict[tuple, ExpertPlan] = {}

    @property
    def horizon(self) -> int:
        return self.params.horizon

    @property
    def required_inputs(self) -> frozenset[str]:
        return frozenset(f"extra:{k}" for k in REQUIRED_EXTRAS)

    def _plan(self, condition: str, seed: int, object_init: np.ndarray) -> ExpertPlan:
        key = (condition, seed, object_init.tobytes())
        if key not in self._plans:
            if condition not in self._planners:
                model = self.task.build_model(condition)
                self._planners[condition] = ExpertPlanner(model, self.task, condition)
            rng = expert_rng(seed) if self.params.jitter else None
            mode = choose_mode(self.params.variants, self.task.name, seed, self.params.mode)
            if len(self._plans) > 8:
                self._plans.clear()
            self._plans[key] = self._planners[condition].plan(object_init, rng, mode)
        return self._plans[key]

    def infer(self, request: PolicyRequest) -> PolicyReply:
        start = time.perf_counter()
        ex = request.extras
        missing = [k for k in REQUIRED_EXTRAS if k not in ex]
        if missing:
            raise ValueError(
                f"the expert policy needs the robot's privileged observations (missing extras "
                f"{missing}): use robot mujoco_aloha with robot.params.privileged: true"
            )
        names = list(self.task.conditions)
        index = int(np.asarray(ex["condition_index"]).reshape(-1)[0])
        if not 0 <= index < len(names):
            raise ValueError(f"condition_index {index} is not a condition of {self.task.name!r}")
        seed = int(np.asarray(ex["episode_seed"]).reshape(-1)[0])
        plan = self._plan(names[index], seed, np.asarray(ex["object_init"], dtype=np.float64))
        # Episode time of the observation's stamp; action i is due on the tick grid at
        # stamp + start_offset_s + i * h (k0 is the first tick after the stamp).
        t_obs = float(np.asarray(ex["episode_time"]).reshape(-1)[0])
        t_first = t_obs + request.start_offset_s
        h = self.spec.control_period
        actions = np.stack([plan.action_at(t_first + i * h) for i in range(self.horizon)])
        return PolicyReply(
            actions=actions, timing={"model_s": time.perf_counter() - start, "pre_s": 0.0}
        )

    def metadata(self) -> dict:
        return {"policy": "expert", "task": self.task.name, "horizon": self.horizon}
