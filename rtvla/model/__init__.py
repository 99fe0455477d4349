"""The compact pi0.5-shaped flow policy: prefix encoder, action expert, normalization."""

from rtvla.model.config import FlowModelConfig
from rtvla.model.normalize import Normalizer
from rtvla.model.policy import FlowPolicyModel, PrefixCache, PrefixInputs
from rtvla.model.tokenizer import ByteTokenizer

__all__ = [
    "ByteTokenizer",
    "FlowModelConfig",
    "FlowPolicyModel",
    "Normalizer",
    "PrefixCache",
    "PrefixInputs",
]
