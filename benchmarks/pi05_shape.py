"""A flow policy with pi0.5's shape, random weights: what a policy call costs at the report's scale.

Timing needs the shapes, not the training, so this is pi0.5's compute graph written small:
- a SigLIP-So400m-sized ViT (patch 14, 224x224 -> 256 tokens a view, 27 layers, width 1152,
  MLP 4304, 16 heads) per view, projected to the prefix width;
- a Gemma-2B-sized prefix (18 layers, width 2048, 8 query heads of 256 over 1 KV head
  (multi-query), GeGLU MLP 16384, RoPE, RMSNorm, vocabulary 257,152) over three views and a
  prompt, run once per call; its per-layer keys/values are the cache;
- a Gemma-300M-sized action expert (18 layers, width 1024, the same 8 x 256 / 1 KV head
  attention, GeGLU MLP 4096) over 50 action tokens of 32 dims; layer l's queries attend to the
  prefix cache of layer l and to the action tokens (openpi's shared-attention layout), with
  pi0.5's adaRMS time conditioning (scale, shift, gate per norm) from the flow time t and the
  target time s (SnapFlow's two-time input, which the two-stage sampler needs).

Facts from openpi's `gemma.get_config` / `siglip` (read, not copied). Not modelled: resizing
the cameras' frames to 224x224 (the report's T_cond includes it; inputs here are 224x224
uint8 already), prompt padding masks (the prompt is all valid), the state as discretized text
tokens (part of the ~48 prompt tokens), LoRA. The last prefix layer's MLP is skipped: its
output feeds nothing (under jit XLA drops it too). `encode` / `velocity` mirror
rtvla.model.FlowPolicyModel's contract.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn


def _sdpa_has_gqa() -> bool:
    try:
        q, kv = torch.zeros(1, 2, 1, 2), torch.zeros(1, 1, 1, 2)
        F.scaled_dot_product_attention(q, kv, kv, enable_gqa=True)
    except TypeError:
        return False
    return True


_HAS_GQA = _sdpa_has_gqa()


@dataclass(frozen=True)
class Pi05Shape:
    """Sizes: `SIZES["full"]` is pi0.5's; `SIZES["tiny"]` is the same code for a CPU test."""

    views: int = 3
    image_size: int = 224
    patch: int = 14
    vit_width: int = 1152
    vit_layers: int = 27
    vit_heads: int = 16
    vit_mlp: int = 4304
    prompt_tokens: int = 48
    vocab: int = 257_152
    width: int = 2048
    layers: int = 18  # the expert has as many layers: layer l reads the prefix's layer-l cache
    heads: int = 8
    kv_heads: int = 1
    head_dim: int = 256
    mlp: int = 16_384
    expert_width: int = 1024
    expert_mlp: int = 4096
    horizon: int = 50
    action_dim: int = 32

    def __post_init__(self) -> None:
        if self.image_size % self.patch:
            raise ValueError(
                f"image_size {self.image_size} is not a multiple of patch {self.patch}"
            )
        if self.heads % self.kv_heads:
            raise ValueError(f"heads {self.heads} is not a multiple of kv_heads {self.kv_heads}")
        if self.vit_width % self.vit_heads:
            raise ValueError(f"vit_width {self.vit_width} is not divisible by {self.vit_heads}")
        if self.head_dim % 2:
            raise ValueError(f"head_dim {self.head_dim} must be even (RoPE)")

    @property
    def image_tokens(self) -> int:
        return (self.image_size // self.patch) ** 2

    @property
    def prefix_tokens(self) -> int:
        return self.views * self.image_tokens + self.prompt_tokens

    def work(self) -> dict[str, float]:
        """Matmul FLOPs of `encode` and of one `velocity` (batch 1), and the bytes of weights
        one velocity call reads at 2 bytes a parameter: what bounds T_cond (compute) and T_step
        (weight traffic) on a given GPU. Norms, RoPE and other elementwise work left out."""
        hd, kvd = self.heads * self.head_dim, self.kv_heads * self.head_dim
        p, h, n = self.prefix_tokens, self.horizon, self.views * self.image_tokens
        vit = self.vit_layers * (
            2 * n * (4 * self.vit_width**2 + 2 * self.vit_width * self.vit_mlp)
            + 4 * self.views * self.image_tokens**2 * self.vit_width
        )
        vit += 2 * n * (3 * self.patch**2 * self.vit_width + self.vit_width * self.width)

        def layer(w: int, mlp: int, tokens: int, keys: int) -> float:
            proj = 2 * tokens * (w * hd + 2 * w * kvd + hd * w + 3 * w * mlp)
            return proj + 4 * tokens * keys * hd

        encode = vit + self.layers * layer(self.width, self.mlp, p, p)
        expert_params = self.layers * (
            self.expert_width * (2 * hd + 2 * kvd) + 3 * self.expert_width * self.expert_mlp
        )
        ada = (2 * self.layers + 1) * 3 * self.expert_width**2
        step = self.layers * layer(self.expert_width, self.expert_mlp, h, p + h)
        step += 2 * h * 2 * self.action_dim * self.expert_width + 2 * ada
        return {
            "encode_flop": float(encode),
            "step_flop": float(step),
            "step_weight_bytes": 2.0 * (expert_params + ada),
        }


SIZES = {
    "full": Pi05Shape(),
    "tiny": replace(
        Pi05Shape(),
        image_size=28,
        vit_width=32,
        vit_layers=2,
        vit_heads=2,
        vit_mlp=64,
        prompt_tokens=8,
        vocab=512,
        width=64,
        layers=2,
        heads=4,
        head_dim=16,
        mlp=128,
        expert_width=32,
        expert_mlp=64,
    ),
}


class RMSNorm(nn.Module):
    """Gemma's RMSNorm (weight stored as 1 + w); with `cond`, pi0.5's adaRMS: scale and shift
    from the time conditioning, plus a gate for the residual branch."""

    def __init__(self, width: int, cond: bool = False) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(width))
        self.ada = nn.Linear(width, 3 * width) if cond else None

    def forward(self, x: torch.Tensor, cond: torch.Tensor | None = None):
        var = x.float().pow(2).mean(-1, keepdim=True)
        y = (x.float() * torch.rsqrt(var + 1e-6)).to(x.dtype)
        if self.ada is None:
            return y * (1 + self.weight), None
        scale, shift, gate = self.ada(cond).chunk(3, dim=-1)
        return y * (1 + scale) + shift, gate


class GeGLU(nn.Module):
    def __init__(self, width: int, hidden: int) -> None:
        super().__init__()
        self.gate = nn.Linear(width, hidden, bias=False)
        self.up = nn.Linear(width, hidden, bias=False)
        self.down = nn.Linear(hidden, width, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.down(F.gelu(self.gate(x), approximate="tanh") * self.up(x))


def rope_tables(positions: int, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    inv = 1.0 / (10_000 ** (torch.arange(0, dim, 2, dtype=torch.float32) / dim))
    angle = torch.arange(positions, dtype=torch.float32)[:, None] * inv[None]
    return torch.cos(angle), torch.sin(angle)  # (positions, dim / 2)


def apply_rope(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """x (B, heads, N, dim) with tables (N, dim / 2): rotate the two halves (as Gemma)."""
    a, b = x.float().chunk(2, dim=-1)
    return torch.cat([a * cos - b * sin, b * cos + a * sin], dim=-1).to(x.dtype)


class MQAttention(nn.Module):
    """Gemma attention: `heads` query heads over `kv_heads` key/value heads, no biases."""

    def __init__(self, width: int, s: Pi05Shape) -> None:
        super().__init__()
        self.s = s
        self.q = nn.Linear(width, s.heads * s.head_dim, bias=False)
        self.kv = nn.Linear(width, 2 * s.kv_heads * s.head_dim, bias=False)
        self.o = nn.Linear(s.heads * s.head_dim, width, bias=False)

    def project(self, x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor):
        b, n, _ = x.shape
        s = self.s
        q = self.q(x).view(b, n, s.heads, s.head_dim).transpose(1, 2)
        k, v = self.kv(x).view(b, n, 2, s.kv_heads, s.head_dim).permute(2, 0, 3, 1, 4)
        return apply_rope(q, cos, sin), apply_rope(k, cos, sin), v

    def attend(self, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
        if self.s.kv_heads == self.s.heads:
            y = F.scaled_dot_product_attention(q, k, v)
        elif _HAS_GQA:  # the kernels read the one KV head for all query heads
            y = F.scaled_dot_product_attention(q, k, v, enable_gqa=True)
        else:  # torch < 2.5: repeat the KV heads (same result, more memory traffic)
            rep = self.s.heads // self.s.kv_heads
            y = F.scaled_dot_product_attention(
                q, k.repeat_interleave(rep, 1), v.repeat_interleave(rep, 1)
            )
        b, _, n, _ = y.shape
        return self.o(y.transpose(1, 2).reshape(b, n, -1))


class PrefixLayer(nn.Module):
    def __init__(self, s: Pi05Shape) -> None:
        super().__init__()
        self.norm1, self.norm2 = RMSNorm(s.width), RMSNorm(s.width)
        self.attn = MQAttention(s.width, s)
        self.mlp = GeGLU(s.width, s.mlp)

    def forward(self, x, cos, sin):
        h, _ = self.norm1(x)
        q, k, v = self.attn.project(h, cos, sin)
        x = x + self.attn.attend(q, k, v)  # the prefix attends to itself bidirectionally
        h, _ = self.norm2(x)
        return x + self.mlp(h), (k, v)


class ExpertLayer(nn.Module):
    def __init__(self, s: Pi05Shape) -> None:
        super().__init__()
        w = s.expert_width
        self.norm1, self.norm2 = RMSNorm(w, cond=True), RMSNorm(w, cond=True)
        self.attn = MQAttention(w, s)
        self.mlp = GeGLU(w, s.expert_mlp)

    def forward(self, x, cond, prefix_kv, cos, sin):
        h, gate = self.norm1(x, cond)
        q, k, v = self.attn.project(h, cos, sin)
        pk, pv = prefix_kv
        if pk.shape[0] != x.shape[0]:  # one cached prefix for a batch of samples
            pk, pv = pk.expand(x.shape[0], -1, -1, -1), pv.expand(x.shape[0], -1, -1, -1)
        x = x + gate * self.attn.attend(q, torch.cat([pk, k], 2), torch.cat([pv, v], 2))
        h, gate = self.norm2(x, cond)
        return x + gate * self.mlp(h)


class ViTLayer(nn.Module):
    def __init__(self, s: Pi05Shape) -> None:
        super().__init__()
        w = s.vit_width
        self.heads = s.vit_heads
        self.norm1, self.norm2 = nn.LayerNorm(w), nn.LayerNorm(w)
        self.qkv = nn.Linear(w, 3 * w)
        self.out = nn.Linear(w, w)
        self.fc1, self.fc2 = nn.Linear(w, s.vit_mlp), nn.Linear(s.vit_mlp, w)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, w = x.shape
        q, k, v = self.qkv(self.norm1(x)).view(b, n, 3, self.heads, -1).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, w)
        x = x + self.out(y)
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x)), approximate="tanh"))


class VisionEncoder(nn.Module):
    """SigLIP-shaped ViT: patch conv, learned positions, pre-LN blocks, then the projector."""

    def __init__(self, s: Pi05Shape) -> None:
        super().__init__()
        self.patch = nn.Conv2d(3, s.vit_width, s.patch, stride=s.patch)
        self.pos = nn.Parameter(torch.randn(s.image_tokens, s.vit_width) * 0.02)
        self.layers = nn.ModuleList(ViTLayer(s) for _ in range(s.vit_layers))
        self.norm = nn.LayerNorm(s.vit_width)
        self.project = nn.Linear(s.vit_width, s.width)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(B, views, 3, H, W) uint8 -> (B, views * tokens, width)."""
        b = images.shape[0]
        x = images.flatten(0, 1).to(self.pos.dtype) * (2.0 / 255.0) - 1.0
        x = self.patch(x).flatten(2).transpose(1, 2) + self.pos
        for layer in self.layers:
            x = layer(x)
        return self.project(self.norm(x)).reshape(b, -1, self.project.out_features)


def time_embedding(t: torch.Tensor, freqs: torch.Tensor) -> torch.Tensor:
    """openpi's sin-cos embedding of a flow time; t (B,) float32 -> (B, 2 * len(freqs))."""
    angle = t[:, None] * freqs[None]
    return torch.cat([torch.sin(angle), torch.cos(angle)], dim=-1)


class Pi05ShapedPolicy(nn.Module):
    """`encode(images, prompt)` once a call -> per-layer (k, v); `velocity(cache, x, t, s)` per NFE.

    t and s are (B,) float32 tensors on the model's device (never Python floats converted
    inside: a host-to-device copy cannot be captured in a CUDA graph).
    """

    def __init__(self, shape: Pi05Shape) -> None:
        super().__init__()
        s = self.shape = shape
        self.vision = VisionEncoder(s)
        self.embed = nn.Embedding(s.vocab, s.width)
        nn.init.normal_(self.embed.weight, std=0.02)
        self.prefix = nn.ModuleList(PrefixLayer(s) for _ in range(s.layers))
        w = s.expert_width
        self.action_in = nn.Linear(s.action_dim, w)
        self.time_mlp = nn.Sequential(nn.Linear(2 * w, w), nn.SiLU(), nn.Linear(w, w), nn.SiLU())
        self.expert = nn.ModuleList(ExpertLayer(s) for _ in range(s.layers))
        self.final_norm = RMSNorm(w, cond=True)
        self.action_out = nn.Linear(w, s.action_dim)
        cos, sin = rope_tables(s.prefix_tokens + s.horizon, s.head_dim)
        self.register_buffer("rope_cos", cos, persistent=False)
        self.register_buffer("rope_sin", sin, persistent=False)
        period = 4e-3 * (4.0 / 4e-3) ** torch.linspace(0.0, 1.0, w // 2)
        self.register_buffer("time_freqs", 2 * math.pi / period, persistent=False)

    def encode(self, images: torch.Tensor, prompt: torch.Tensor) -> list[tuple[torch.Tensor, ...]]:
        """images (B, views, 3, H, W) uint8, prompt (B, prompt_tokens) int64 -> cache."""
        s = self.shape
        if images.shape[1:] != (s.views, 3, s.image_size, s.image_size):
            raise ValueError(
                f"images must be (B, {s.views}, 3, {s.image_size}, {s.image_size}), "
                f"got {tuple(images.shape)}"
            )
        if prompt.shape[1:] != (s.prompt_tokens,):
            raise ValueError(f"prompt must be (B, {s.prompt_tokens}), got {tuple(prompt.shape)}")
        x = torch.cat([self.vision(images), self.embed(prompt) * math.sqrt(s.width)], dim=1)
        cos, sin = self.rope_cos[: x.shape[1]], self.rope_sin[: x.shape[1]]
        cache = []
        for layer in self.prefix[:-1]:
            x, kv = layer(x, cos, sin)
            cache.append(kv)
        # the last layer's MLP feeds nothing (no logits): only its keys and values are needed
        h, _ = self.prefix[-1].norm1(x)
        _, k, v = self.prefix[-1].attn.project(h, cos, sin)
        cache.append((k, v))
        return cache

    def velocity(self, cache, x: torch.Tensor, t: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """v(x, t -> s) for x (B, H, D); t, s (B,) float32."""
        sh = self.shape
        if x.shape[1:] != (sh.horizon, sh.action_dim):
            raise ValueError(f"x must be (B, {sh.horizon}, {sh.action_dim}), got {tuple(x.shape)}")
        temb = torch.cat(
            [time_embedding(t, self.time_freqs), time_embedding(t - s, self.time_freqs)], -1
        )
        cond = self.time_mlp(temb.to(x.dtype))[:, None, :]
        p = sh.prefix_tokens
        cos, sin = self.rope_cos[p : p + sh.horizon], self.rope_sin[p : p + sh.horizon]
        h = self.action_in(x)
        for layer, kv in zip(self.expert, cache, strict=True):
            h = layer(h, cond, kv, cos, sin)
        h, _ = self.final_norm(h, cond)
        return self.action_out(h)

    def parameter_counts(self) -> dict[str, int]:
        """Parameters by part: the vision encoder, the Gemma-2B prefix (with its embedding table)
        and the action expert (with its adaRMS modulation, counted apart too)."""

        def count(*modules: nn.Module) -> int:
            return sum(p.numel() for m in modules for p in m.parameters())

        ada = sum(
            count(n.ada) for layer in self.expert for n in (layer.norm1, layer.norm2)
        ) + count(self.final_norm.ada)
        expert = count(self.expert, self.action_in, self.time_mlp, self.final_norm, self.action_out)
        return {
            "vision": count(self.vision),
            "prefix": count(self.embed, self.prefix),
            "prefix_embedding": count(self.embed),
            "expert": expert,
            "expert_adarms": ada,
            "total": count(self),
        }


def build(
    size: str = "full",
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.bfloat16,
    seed: int = 0,
) -> Pi05ShapedPolicy:
    """The model with random weights, built on `device` (3.3 B parameters at full size: build it
    where it will run), in `dtype`, in eval mode without gradients."""
    if size not in SIZES:
        raise ValueError(f"unknown size {size!r}; choose from {sorted(SIZES)}")
    torch.manual_seed(seed)
    with torch.device(device):
        model = Pi05ShapedPolicy(SIZES[size])
    tables = {n: getattr(model, n) for n in ("rope_cos", "rope_sin", "time_freqs")}
    model.to(dtype).eval().requires_grad_(False)
    for name, table in tables.items():  # the angle tables stay float32, as Gemma computes them
        setattr(model, name, table)
    return model


def example_inputs(
    shape: Pi05Shape, batch: int = 1, device: str | torch.device = "cpu", seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Random uint8 views and prompt ids of the model's fixed shape."""
    g = torch.Generator().manual_seed(seed)
    views = (batch, shape.views, 3, shape.image_size, shape.image_size)
    images = torch.randint(0, 256, views, generator=g, dtype=torch.uint8)
    prompt = torch.randint(0, shape.vocab, (batch, shape.prompt_tokens), generator=g)
    return images.to(device), prompt.to(device)
