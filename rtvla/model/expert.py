"""The action expert: H action tokens attending to the cached prefix, conditioned on flow
time t and target time s (SnapFlow) per token, with one extra per-token input channel.

Per-token times let training-time RTC mark prefix tokens clean (t = 0); the channel carries
Legato's anchor weight. Time conditioning is adaLN-zero (as DiT; pi0.5 uses adaRMS).
"""

from __future__ import annotations

import torch
from torch import nn

from rtvla.model.config import FlowModelConfig
from rtvla.model.layers import CrossAttention, Mlp, SelfAttention, time_embedding


def _modulate(x: torch.Tensor, shift: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    return x * (1 + scale) + shift


class ExpertBlock(nn.Module):
    def __init__(self, width: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False)
        self.attn = SelfAttention(width, heads)
        self.norm2 = nn.LayerNorm(width)
        self.cross = CrossAttention(width, heads)
        self.norm3 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = Mlp(width, mlp_ratio)
        self.ada = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.ada.weight)
        nn.init.zeros_(self.ada.bias)

    def forward(self, x, cond, kv, prefix_mask):
        s1, c1, g1, s2, c2, g2 = self.ada(cond).chunk(6, dim=-1)
        x = x + g1 * self.attn(_modulate(self.norm1(x), s1, c1))
        x = x + self.cross(self.norm2(x), kv, prefix_mask)
        return x + g2 * self.mlp(_modulate(self.norm3(x), s2, c2))


class ActionExpert(nn.Module):
    def __init__(self, config: FlowModelConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        w = c.width
        self.in_proj = nn.Linear(c.action_dim, w)
        self.pos = nn.Parameter(torch.randn(c.horizon, w) * 0.02)
        self.channel_proj = nn.Linear(1, w)
        self.time_mlp = nn.Sequential(nn.Linear(2 * w, w), nn.SiLU(), nn.Linear(w, w))
        self.blocks = nn.ModuleList(
            ExpertBlock(w, c.heads, c.mlp_ratio) for _ in range(c.expert_layers)
        )
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False)
        self.final_ada = nn.Linear(w, 2 * w)
        nn.init.zeros_(self.final_ada.weight)
        nn.init.zeros_(self.final_ada.bias)
        self.out = nn.Linear(w, c.action_dim)

    def keys_values(self, prefix: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Every block's cross-attention keys and values for this prefix (the per-call cache)."""
        return [block.cross.keys_values(prefix) for block in self.blocks]

    def forward(
        self,
        x: torch.Tensor,
        t: torch.Tensor,
        s: torch.Tensor,
        channel: torch.Tensor,
        kv: list[tuple[torch.Tensor, torch.Tensor]],
        prefix_mask: torch.Tensor,
    ) -> torch.Tensor:
        """x (B, H, D); t, s, channel (B, H), or (B, 1) when equal for all tokens -> v (B, H, D)."""
        w = self.config.width
        t, s = torch.broadcast_tensors(t, s)
        temb = torch.cat([time_embedding(t, w), time_embedding(t - s, w)], dim=-1)
        cond = torch.nn.functional.silu(
            self.time_mlp(temb.to(x.dtype)) + self.channel_proj(channel.unsqueeze(-1))
        )
        h = self.in_proj(x) + self.pos
        for block, block_kv in zip(self.blocks, kv, strict=True):
            h = block(h, cond, block_kv, prefix_mask)
        shift, scale = self.final_ada(cond).chunk(2, dim=-1)
        return self.out(_modulate(self.final_norm(h), shift, scale))
