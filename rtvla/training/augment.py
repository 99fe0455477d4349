"""Image augmentation for training: DrQ's random shift, on uint8 batches.

Why: a conv trunk trained from scratch on a few hundred demonstrations memorizes pixel
positions; shifting each image by a few pixels (edges repeated) makes it localize objects
relative to the scene instead. Draws come from the trainer's generator, so runs reproduce.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def random_shift(images: torch.Tensor, fraction: float, generator: torch.Generator) -> torch.Tensor:
    """(B, 3, H, W) uint8 -> the same shape, each image padded by round(fraction * H) edge
    pixels and cropped back at a uniformly drawn offset (one draw per image)."""
    if images.ndim != 4:
        raise ValueError(f"images must be (B, C, H, W), got {tuple(images.shape)}")
    b, _, h, w = images.shape
    pad = round(fraction * h)
    if pad == 0 or b == 0:
        return images
    padded = F.pad(images.float(), (pad, pad, pad, pad), mode="replicate")
    offsets = torch.randint(0, 2 * pad + 1, (b, 2), generator=generator)
    rows = (offsets[:, 0:1] + torch.arange(h)).to(images.device)  # (B, H)
    cols = (offsets[:, 1:2] + torch.arange(w)).to(images.device)  # (B, W)
    batch = torch.arange(b, device=images.device).view(b, 1, 1)
    shifted = padded.permute(0, 2, 3, 1)[batch, rows[:, :, None], cols[:, None, :]]
    return shifted.permute(0, 3, 1, 2).round().to(torch.uint8).contiguous()
