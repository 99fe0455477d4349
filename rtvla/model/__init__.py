"""The compact pi0.5-shaped flow policy: prefix encoder, action expert, normalization."""

from rtvla.model.checkpoint import Checkpoint, CheckpointError, load_checkpoint, save_checkpoint
from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel, PrefixCache, PrefixInputs
from rtvla.model.tokenizer import ByteTokenizer

__all__ = [
    "ByteTokenizer",
    "Checkpoint",
    "CheckpointError",
    "FlowModelConfig",
    "FlowPolicyModel",
    "Normalizer",
    "PrefixCache",
    "PrefixInputs",
    "load_checkpoint",
    "save_checkpoint",
]
