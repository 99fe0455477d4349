"""A byte-level prompt tokenizer: deterministic, no vocabulary file, nothing to download."""

from __future__ import annotations

import numpy as np

PAD = 0
BOS = 1
OFFSET = 2
VOCAB_SIZE = 256 + OFFSET


class ByteTokenizer:
    """UTF-8 bytes of the normalized prompt, after a BOS token, padded or cut to `length`."""

    vocab_size = VOCAB_SIZE

    def __init__(self, length: int) -> None:
        if length < 2:
            raise ValueError(f"tokenizer length must be >= 2, got {length}")
        self.length = length

    @staticmethod
    def normalize(prompt: str) -> str:
        return " ".join(prompt.lower().split())

    def encode(self, prompt: str) -> tuple[np.ndarray, np.ndarray]:
        """Token ids (length,) int64 and a validity mask (length,) bool."""
        data = self.normalize(prompt).encode("utf-8")[: self.length - 1]
        ids = np.full(self.length, PAD, dtype=np.int64)
        ids[0] = BOS
        ids[1 : 1 + len(data)] = np.frombuffer(data, dtype=np.uint8).astype(np.int64) + OFFSET
        return ids, ids != PAD

    def encode_batch(self, prompts: list[str]) -> tuple[np.ndarray, np.ndarray]:
        pairs = [self.encode(p) for p in prompts]
        return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
