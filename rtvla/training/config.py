"""The schema of `rtvla train CONFIG`. Defaults are the report's Appendix B values."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from rtvla.config.models import PluginRef
from rtvla.model.config import FlowModelConfig

ENVIRONMENT_STATE = "observation.environment_state"


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class GeneratedDataConfig(Strict):
    """`rtvla.training.synthetic` trajectories (no files needed)."""

    episodes: int = Field(20, ge=2)
    length: int = Field(150, ge=2)
    frequency_hz: float = Field(0.5, gt=0)
    image_size: int = Field(32, ge=8)
    fps: float = Field(50.0, gt=0)
    seed: int = 0


class DatasetConfig(Strict):
    kind: Literal["lerobot", "generated"] = "lerobot"
    root: str | None = Field(None, description="LeRobot dataset directory (kind: lerobot)")
    generated: GeneratedDataConfig = Field(default_factory=GeneratedDataConfig)
    val_episodes: int | None = Field(
        None,
        ge=1,
        description="episodes held out for validation: the latest of each task condition in "
        "turn (on cycled conditions, the last N); None: one per condition, at least two",
    )
    train_episodes: int | None = Field(
        None,
        ge=1,
        description="train on only the first N of the episodes not held out, the earliest of "
        "each task condition in turn (the held-out episodes stay the same): for success "
        "against the number of demonstrations; None: all of them",
    )
    state_features: list[str] = Field(
        default_factory=lambda: ["observation.state"],
        min_length=1,
        description="per-frame features concatenated, in order, into the model's state input "
        "(model.state_dim is their total size), e.g. observation.state plus "
        "observation.environment_state (privileged object poses); the flow backend builds "
        "the same vector at run time",
    )

    @model_validator(mode="after")
    def _root(self) -> DatasetConfig:
        if self.kind == "lerobot" and not self.root:
            raise ValueError("dataset.root is required when dataset.kind is 'lerobot'")
        if len(set(self.state_features)) != len(self.state_features):
            raise ValueError(f"dataset.state_features has duplicates: {self.state_features}")
        return self


class OptimizerConfig(Strict):
    """AdamW with linear warm-up then cosine decay to `end_lr` (the report's Appendix B)."""

    lr: float = Field(2.5e-5, gt=0, description="peak learning rate")
    end_lr: float = Field(2.5e-6, ge=0)
    warmup_steps: int = Field(1000, ge=0)
    decay_steps: int | None = Field(None, ge=1, description="None: until the last step")
    betas: tuple[float, float] = (0.9, 0.95)
    eps: float = Field(1e-8, gt=0)
    weight_decay: float = Field(0.01, ge=0)
    grad_clip: float | None = Field(1.0, gt=0, description="max grad norm (None: off)")


class ValidationConfig(Strict):
    every: int = Field(500, ge=1, description="validate every N steps (and at the end)")
    windows: int = Field(256, ge=1, description="evenly spaced held-out windows")
    batch_size: int = Field(64, ge=1)
    seed: int = Field(1234, description="noise and flow times of the validation loss")
    samplers: list[PluginRef] = Field(
        default_factory=list, description="also report action MSE of chunks these samplers draw"
    )


class AugmentConfig(Strict):
    """Image augmentation, training only (the validation windows are never augmented)."""

    random_shift: float = Field(
        0.0,
        ge=0.0,
        lt=0.5,
        description="pad each image by this fraction of its side (edge pixels repeated) and "
        "crop it back at a random offset, per image (DrQ's random shift); 0: off",
    )


class SceneRenderConfig(Strict):
    """Rendered scenes for the auxiliary head: the task's start pose with objects placed as
    `reset` places them, every model camera rendered, the object poses as the target.

    Why: a demonstration shows each initial object placement once, and after the first
    frames the arms' motion gives the object away, so a few hundred demonstrations teach
    the image pathway little localization (the head then guesses the spawn area's middle).
    Thousands of rendered start scenes cost a minute and teach it to find the object."""

    task: str = Field(description="the MuJoCo ALOHA task whose scenes to render")
    conditions: list[str] | None = Field(
        None, description="conditions to cycle through (default: all the task's)"
    )
    count: int = Field(5000, ge=1, description="training scenes, rendered once at start")
    val_count: int = Field(64, ge=1, description="held-out scenes (val_scene_* metrics)")
    width: int = Field(128, ge=8, description="render size: as the demonstrations were recorded")
    height: int = Field(128, ge=8)
    batch_size: int = Field(32, ge=1)
    weight: float = Field(1.0, gt=0, description="its loss weight beside the objective's")
    pretrain_steps: int = Field(
        0,
        ge=0,
        description="before step 0, train the image stems and the head on the scenes alone "
        "this many steps (at optimizer.lr): beside the objective's gradients from the start, "
        "the head can stay at the spawn area's middle for thousands of steps",
    )
    seed: int = 0


class AuxiliaryConfig(Strict):
    """A training-only regression target for the model's auxiliary head (`model.aux_dim`):
    e.g. the simulator's object poses, so the image features learn where the object is.
    The policy never receives these features as an input."""

    features: list[str] = Field(default_factory=lambda: [ENVIRONMENT_STATE], min_length=1)
    weight: float = Field(1.0, gt=0, description="its loss weight beside the objective's")
    target: Literal["frame", "episode_start"] = Field(
        "frame",
        description="frame: each frame's own value; episode_start: the episode's first-frame "
        "value on every frame (the objects' initial poses, which the first grasp needs: "
        "later frames' poses follow from the arms, so per-frame targets let the image "
        "pathway skip finding the object)",
    )
    scenes: SceneRenderConfig | None = Field(
        None,
        description="also regress the object poses of rendered start scenes, each step "
        "(features must then be the robot's object poses, observation.environment_state)",
    )

    @model_validator(mode="after")
    def _scene_features(self) -> AuxiliaryConfig:
        if self.scenes is not None and self.features != [ENVIRONMENT_STATE]:
            raise ValueError(
                f"auxiliary.scenes supplies the object poses ({ENVIRONMENT_STATE}) only, "
                f"but auxiliary.features is {self.features}"
            )
        return self


class TrainConfig(Strict):
    name: str = "train"
    seed: int = 0
    out_dir: str = "checkpoints/train"
    steps: int = Field(30000, ge=1)
    batch_size: int = Field(16, ge=1)
    dataset: DatasetConfig
    model: FlowModelConfig = Field(default_factory=FlowModelConfig)
    objective: PluginRef = Field(default_factory=lambda: PluginRef(name="two_stage"))
    optimizer: OptimizerConfig = Field(default_factory=OptimizerConfig)
    validation: ValidationConfig = Field(default_factory=ValidationConfig)
    checkpoint_every: int = Field(1000, ge=1)
    log_every: int = Field(10, ge=1)
    device: str = "cpu"
    torch_threads: int | None = Field(None, ge=1)
    progress: bool = True
    augment: AugmentConfig = Field(default_factory=AugmentConfig)
    auxiliary: AuxiliaryConfig | None = None
    init_from: str | None = Field(
        None,
        description="start from this checkpoint's weights (same model config) with a fresh "
        "optimizer and schedule: e.g. fine-tune a flow-matching model with two_stage",
    )

    @model_validator(mode="after")
    def _auxiliary(self) -> TrainConfig:
        if bool(self.model.aux_dim) != (self.auxiliary is not None):
            raise ValueError(
                f"model.aux_dim is {self.model.aux_dim} but auxiliary is "
                f"{'set' if self.auxiliary else 'unset'}: give both (the head and its target) "
                "or neither"
            )
        if self.augment.random_shift and not self.model.cameras:
            raise ValueError("augment.random_shift needs model.cameras (there are no images)")
        if self.auxiliary and set(self.auxiliary.features) & set(self.dataset.state_features):
            raise ValueError(
                f"auxiliary.features {self.auxiliary.features} are also model inputs in "
                f"dataset.state_features {self.dataset.state_features}"
            )
        return self
