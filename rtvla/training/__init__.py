"""Training the flow policy: data windows, objectives' loop, checkpoints."""

from rtvla.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from rtvla.training.config import TrainConfig
from rtvla.training.data import InMemoryEpisodes, TrainBatch, WindowSampler
from rtvla.training.trainer import Trainer, TrainResult

__all__ = [
    "Checkpoint",
    "CheckpointError",
    "InMemoryEpisodes",
    "TrainBatch",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "WindowSampler",
    "load_checkpoint",
    "save_checkpoint",
]
