"""The prefix encoder: camera images, prompt tokens and robot state into one token sequence.

pi0.5 runs a large VLM over this prefix; here a small conv/patch stem and a few transformer
layers play that role. The output is computed once per policy call and cached.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from rtvla.model.config import FlowModelConfig
from rtvla.model.tokenizer import VOCAB_SIZE


def prepare_images(images: torch.Tensor, size: int) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, size, size) uint8, the same way in training and inference."""
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be (B, H, W, 3), got {tuple(images.shape)}")
    x = images.permute(0, 3, 1, 2)
    if x.shape[-2:] == (size, size):
        return x.to(torch.uint8).contiguous()
    y = F.interpolate(x.float(), size=(size, size), mode="bilinear", antialias=True)
    return y.round().clamp(0, 255).to(torch.uint8)


class PatchStem(nn.Module):
    """Two stride-2 convolutions then a patchifying one: total stride = patch_size."""

    def __init__(self, width: int, patch: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 32, 3, stride=2, padding=1)
        self.conv2 = nn.Conv2d(32, 64, 3, stride=2, padding=1)
        self.patch = nn.Conv2d(64, width, patch // 4, stride=patch // 4)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float() * (2.0 / 255.0) - 1.0
        x = F.gelu(self.conv1(x))
        x = F.gelu(self.conv2(x))
        return self.patch(x).flatten(2).transpose(1, 2)  # (B, tokens, width)


class SpatialSoftmax(nn.Module):
    """Feature maps (B, K, h, w) -> the expected image position of each map, (B, K, 2) in
    [-1, 1]: a keypoint per channel (Levine et al. 2016), with a learned temperature."""

    def __init__(self) -> None:
        super().__init__()
        self.log_temperature = nn.Parameter(torch.zeros(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        weights = torch.softmax(x.flatten(2) / self.log_temperature.exp(), dim=-1)
        ys = torch.linspace(-1.0, 1.0, h, device=x.device, dtype=x.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=x.device, dtype=x.dtype)
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).view(h * w, 2)
        return weights @ grid  # (B, K, 2): x then y


class KeypointStem(nn.Module):
    """A small conv trunk (total stride 4) and a spatial softmax: K (x, y) keypoints per image.

    Cheap enough to train on a CPU and quick to learn object positions, where patch tokens
    from scratch need far more data (the 64x64 patch model rarely found the cube).
    """

    def __init__(self, keypoints: int, channels: int) -> None:
        super().__init__()
        c = channels
        self.trunk = nn.Sequential(
            nn.Conv2d(3, c, 5, stride=2, padding=2),
            nn.GroupNorm(4, c),
            nn.GELU(),
            nn.Conv2d(c, c, 3, stride=2, padding=1),
            nn.GroupNorm(4, c),
            nn.GELU(),
            nn.Conv2d(c, 2 * c, 3, padding=1),
            nn.GroupNorm(4, 2 * c),
            nn.GELU(),
            nn.Conv2d(2 * c, keypoints, 1),
        )
        self.softmax = SpatialSoftmax()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.softmax(self.trunk(x.float() * (2.0 / 255.0) - 1.0))


class PrefixEncoder(nn.Module):
    def __init__(self, config: FlowModelConfig) -> None:
        super().__init__()
        c = config
        self.config = c
        w = c.width
        if c.cameras and c.image_encoder == "patches":
            self.stem = PatchStem(w, c.patch_size)
            self.image_pos = nn.Parameter(torch.randn(c.image_tokens, w) * 0.02)
            self.camera_emb = nn.Parameter(torch.randn(len(c.cameras), w) * 0.02)
        if c.cameras and c.image_encoder == "keypoints":
            self.keypoint_stems = nn.ModuleDict(
                {cam: KeypointStem(c.keypoints, c.trunk_channels) for cam in c.cameras}
            )
            self.keypoint_proj = nn.Sequential(nn.Linear(2, w), nn.GELU(), nn.Linear(w, w))
            self.keypoint_emb = nn.Parameter(torch.randn(len(c.cameras), c.keypoints, w) * 0.02)
            if c.aux_dim:
                n = len(c.cameras) * c.keypoints * 2
                self.aux_head = nn.Sequential(
                    nn.Linear(n, 256), nn.GELU(), nn.Linear(256, c.aux_dim)
                )
            if c.aux_token:
                self.aux_proj = nn.Sequential(nn.Linear(c.aux_dim, w), nn.GELU(), nn.Linear(w, w))
        self.token_emb = nn.Embedding(VOCAB_SIZE, w)
        self.prompt_pos = nn.Parameter(torch.randn(c.prompt_tokens, w) * 0.02)
        self.state_proj = nn.Linear(c.state_dim, w)
        self.state_type = nn.Parameter(torch.randn(w) * 0.02)
        layer = nn.TransformerEncoderLayer(
            w,
            c.heads,
            int(w * c.mlp_ratio),
            dropout=0.0,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.layers = (
            nn.TransformerEncoder(layer, c.prefix_layers, enable_nested_tensor=False)
            if c.prefix_layers
            else None
        )
        self.norm = nn.LayerNorm(w)

    @staticmethod
    def _check_camera(cam: str, images: dict[str, torch.Tensor]) -> None:
        if cam not in images:
            raise KeyError(f"camera {cam!r} missing from the inputs (have {sorted(images)})")

    def keypoints(self, images: dict[str, torch.Tensor]) -> list[torch.Tensor]:
        """Each camera's (B, K, 2) keypoints, in `config.cameras` order (keypoint encoder)."""
        for cam in self.config.cameras:
            self._check_camera(cam, images)
        return [self.keypoint_stems[cam](images[cam]) for cam in self.config.cameras]

    def auxiliary(self, images: dict[str, torch.Tensor]) -> torch.Tensor:
        """The auxiliary head's prediction (B, aux_dim) from the images alone: what it
        regresses needs no state or prompt (e.g. rendered scenes, `auxiliary.scenes`)."""
        if not self.config.aux_dim:  # aux_dim > 0 implies the keypoints encoder
            raise ValueError("the model has no auxiliary head (model.aux_dim is 0)")
        return self._head(self.keypoints(images))

    def _head(self, keypoints: list[torch.Tensor]) -> torch.Tensor:
        return self.aux_head(torch.cat(keypoints, dim=1).flatten(1))

    def forward(
        self,
        state: torch.Tensor,
        prompt_ids: torch.Tensor,
        prompt_mask: torch.Tensor,
        images: dict[str, torch.Tensor],
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Normalized state (B, S), prompt ids/mask (B, L), images {cam: (B, 3, h, w) uint8}.

        Returns prefix tokens (B, P, W), their validity mask (B, P) and, in training mode with
        `aux_dim` > 0, the auxiliary head's prediction (B, aux_dim) (else None).
        """
        c = self.config
        b = state.shape[0]
        parts, masks = [], []
        keypoints = self.keypoints(images) if c.image_encoder == "keypoints" else []
        for i, cam in enumerate(c.cameras):
            if c.image_encoder == "keypoints":
                tokens = self.keypoint_proj(keypoints[i]) + self.keypoint_emb[i]
            else:
                self._check_camera(cam, images)
                tokens = self.stem(images[cam]) + self.image_pos + self.camera_emb[i]
            parts.append(tokens)
            masks.append(torch.ones(b, tokens.shape[1], dtype=torch.bool, device=state.device))
        aux = None
        if c.aux_token or (c.aux_dim and self.training):  # the true pose is never an input
            aux = self._head(keypoints)
        if c.aux_token:  # the image-based estimate, its gradient stopped: the head stays a
            # pose estimator trained by the auxiliary losses only
            parts.append(self.aux_proj(aux.detach()).unsqueeze(1))
            masks.append(torch.ones(b, 1, dtype=torch.bool, device=state.device))
        if not self.training:
            aux = None
        parts.append(self.token_emb(prompt_ids) + self.prompt_pos)
        masks.append(prompt_mask.bool())
        parts.append((self.state_proj(state) + self.state_type).unsqueeze(1))
        masks.append(torch.ones(b, 1, dtype=torch.bool, device=state.device))
        x = torch.cat(parts, dim=1)
        mask = torch.cat(masks, dim=1)
        if self.layers is not None:
            x = self.layers(x, src_key_padding_mask=~mask)
        return self.norm(x), mask, aux
