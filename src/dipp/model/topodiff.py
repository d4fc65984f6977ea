"""Topo-Diff: the dual-channel conditional diffusion model (paper Sec. IV-C-1, V-C).

A diffusers ``UNet2DConditionModel`` denoises the 2-channel field x_t = [U_topo,t, U_nav,t]. The
condition is kept apart from the diffused data: a ResNet-18 encodes the partial map m_t into a vector,
which is concatenated with a learned embedding of the goal (6 goals + a null token), and an MLP turns
the pair into a few cross-attention tokens. The timestep goes through the UNet's own sinusoidal
embedding. Fields live in [-1, 1] inside the model (x0 * 2 - 1) and in [0, 1] outside.

With ``ModelConfig.layout`` it also imagines the window's layout (room-class scores and every goal's
U_nav, seen or not): as extra UNet outputs trained directly ("head"), or as extra channels of x_t,
generated with the fields ("generated"); dipp.model.sampling reads either.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from diffusers import UNet2DConditionModel
from torch import nn

from dipp.config import DiffusionConfig, ModelConfig, from_dict, to_dict
from dipp.model.base import PotentialModelMixin, goal_planes, stored_config
from dipp.model.checkpoint import CONFIG_NAME, CheckpointError, load_into, loaded_info, open_checkpoint
from dipp.model.encoder import ResNet18Encoder

KIND = "diffusion"  # config.json's "kind" (absent in older checkpoints, which are all diffusion models)


def resize_map(m: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) map to size x size. Max-pooling keeps a one-cell object or agent mark when
    shrinking (as SemExp/PONI downsample semantic maps); bilinear when growing."""
    if m.shape[-2:] == (size, size):
        return m
    if m.shape[-2] % size == 0 and m.shape[-1] % size == 0:  # whole blocks: the same result, faster
        return F.max_pool2d(m, (m.shape[-2] // size, m.shape[-1] // size))
    if m.shape[-2] >= size and m.shape[-1] >= size:
        return F.adaptive_max_pool2d(m, size)
    return F.interpolate(m, size=(size, size), mode="bilinear", align_corners=False)


def resize_field(u: torch.Tensor, size: int | tuple[int, int]) -> torch.Tensor:
    """(B, K, H, W) smooth potential fields: area-average when shrinking, bilinear when growing."""
    hw = (size, size) if isinstance(size, int) else tuple(size)
    if tuple(u.shape[-2:]) == hw:
        return u
    mode = "area" if u.shape[-2] >= hw[0] and u.shape[-1] >= hw[1] else "bilinear"
    return F.interpolate(u, size=hw, mode=mode, **({} if mode == "area" else {"align_corners": False}))


def resize_classes(c: torch.Tensor, size: int, num_classes: int, unknown: int) -> torch.Tensor:
    """(B, H, W) int64 class rasters to size x size: each new cell takes the class covering most of it
    (area weights; the lowest on a tie), or ``unknown`` where cells of no class 0..num_classes-1 cover
    most of it. Nearest-neighbour when growing."""
    if tuple(c.shape[-2:]) == (size, size):
        return c
    if c.shape[-2] < size or c.shape[-1] < size:
        return F.interpolate(c[:, None].float(), size=(size, size), mode="nearest")[:, 0].long()
    other = (c < 0) | (c >= num_classes)
    onehot = F.one_hot(torch.where(other, torch.full_like(c, num_classes), c), num_classes + 1)
    b, h, w = c.shape
    if h % size == 0 and w % size == 0:  # whole blocks: count each block's classes
        fh, fw = h // size, w // size
        share = onehot.reshape(b, size, fh, size, fw, num_classes + 1).sum(dim=(2, 4)).permute(0, 3, 1, 2)
        share = share.float() / (fh * fw)
    else:
        share = F.interpolate(onehot.permute(0, 3, 1, 2).float(), size=(size, size), mode="area")
    out = share[:, :num_classes].argmax(dim=1)
    return torch.where(share[:, num_classes] > 0.5, torch.full_like(out, unknown), out)


class TopoDiff(PotentialModelMixin, nn.Module):
    """eps_theta(x_t, t, m, g). ``goal`` is an int64 tensor of goal indices; ``null_goal`` (= 6) or -1
    selects the null token."""

    def __init__(self, config: ModelConfig | None = None, diffusion: DiffusionConfig | None = None):
        super().__init__()
        self.config = config or ModelConfig()
        self.diffusion_config = diffusion or DiffusionConfig()
        self.checkpoint_info: dict[str, Any] = {}  # where from_pretrained loaded it from
        c = self.config
        self.encoder = ResNet18Encoder(c.map_channels, c.encoder_widths, c.map_feature_dim, c.encoder_pool,
                                       c.encoder_norm)
        self.goal_embedding = nn.Embedding(c.num_goals + 1, c.goal_embed_dim)
        self.context_mlp = nn.Sequential(
            nn.Linear(c.map_feature_dim + c.goal_embed_dim, c.context_hidden_dim), nn.SiLU(),
            nn.Linear(c.context_hidden_dim, c.context_tokens * c.cross_attention_dim))
        down = tuple("CrossAttnDownBlock2D" if a else "DownBlock2D" for a in c.cross_attention_levels)
        up = tuple("CrossAttnUpBlock2D" if a else "UpBlock2D" for a in reversed(c.cross_attention_levels))
        self.unet = UNet2DConditionModel(
            sample_size=c.input_size, in_channels=c.unet_in_channels,
            out_channels=c.unet_out_channels,
            down_block_types=down, up_block_types=up, block_out_channels=tuple(c.block_out_channels),
            layers_per_block=c.layers_per_block, norm_num_groups=c.norm_num_groups,
            cross_attention_dim=c.cross_attention_dim,
            attention_head_dim=c.attention_heads,  # diffusers' (legacy) name for the number of heads
        )

    # ------------------------------------------------------------------------------- condition
    def encode_map(self, m: torch.Tensor) -> torch.Tensor:
        if m.ndim != 4 or m.shape[1] != self.config.map_channels:
            raise ValueError(f"map must be (B, {self.config.map_channels}, H, W), got {tuple(m.shape)}")
        return self.encoder(m)

    def context(self, map_feature: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Cross-attention context (B, context_tokens, cross_attention_dim) from map feature and goal."""
        h = torch.cat([map_feature, self.goal_embedding(goal)], dim=1)
        return self.context_mlp(h).view(h.shape[0], self.config.context_tokens, self.config.cross_attention_dim)

    def spatial(self, m: torch.Tensor, goal: torch.Tensor) -> torch.Tensor | None:
        """What is stacked onto x_t (B, C', S, S): the map on the model grid (``map_concat``) and the goal
        planes (``goal_planes``); None when the config stacks nothing (the paper's layout)."""
        parts = []
        if self.config.map_concat:
            parts.append(m)
        if self.config.goal_planes:
            parts.append(goal_planes(goal, self.config.num_goals, m.shape[-2:]).to(m.dtype))
        return torch.cat(parts, dim=1) if parts else None

    def denoise(self, x_t: torch.Tensor, t: torch.Tensor, context: torch.Tensor,
                spatial: torch.Tensor | None = None) -> torch.Tensor:
        """The UNet's prediction (noise, x0 or v: ``diffusion_config.prediction_type``) of x_t's
        ``config.diffused_channels``, then a layout head's channels (``config.unet_out_channels`` in
        all); ``spatial`` is
        ``self.spatial(map, goal)`` for the same items, stacked onto x_t (ignored when the config stacks
        nothing)."""
        extra = self.config.unet_in_channels - x_t.shape[1]
        if extra:
            if spatial is None or spatial.shape[1] != extra or spatial.shape[-2:] != x_t.shape[-2:]:
                raise ValueError(f"this model stacks {extra} condition channels onto x_t: denoise needs them "
                                 "on the model grid as `spatial` (TopoDiff.spatial)")
            x_t = torch.cat([x_t, spatial.to(x_t.dtype)], dim=1)
        return self.unet(x_t, t, encoder_hidden_states=context).sample

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, map: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The prediction for x_t (B, diffused_channels, S, S) at timesteps t (B,), given maps (B, C, S, S)
        and goals (B,), as ``denoise``."""
        g = self.goal_tensor(goal, x_t.shape[0])
        return self.denoise(x_t, t, self.context(self.encode_map(map), g), self.spatial(map, g))

    # ----------------------------------------------------------------------------------- files
    def config_dict(self) -> dict[str, Any]:
        return {"kind": KIND, "model": to_dict(self.config), "diffusion": to_dict(self.diffusion_config)}

    @classmethod
    def from_pretrained(cls, path: str | Path, weights: str = "auto", config: ModelConfig | None = None,
                        map_location: str | torch.device = "cpu") -> TopoDiff:
        """Load a checkpoint directory (or a run directory: its best checkpoint, see resolve_checkpoint).

        ``weights``: "ema" (what evaluation uses), "model" (live weights) or "auto" (EMA when present).
        ``config``: the model config the caller expects; a checkpoint made for another raises
        CheckpointError naming the differing fields.
        """
        directory, raw, name = open_checkpoint(Path(path), weights)
        if raw.get("kind", KIND) != KIND:
            raise CheckpointError(f"{directory} holds a {raw['kind']} model, not a diffusion one "
                                  "(dipp.model.load_model opens either)")
        model_cfg = stored_config(ModelConfig, raw, directory, config)
        try:
            diffusion_cfg = from_dict(DiffusionConfig, raw["diffusion"])
        except (TypeError, ValueError) as e:
            raise CheckpointError(f"{directory / CONFIG_NAME}: invalid config: {e}") from None
        model = cls(model_cfg, diffusion_cfg)
        load_into(model, directory, name, raw)
        model.checkpoint_info = loaded_info(directory, name, raw)
        return model.to(map_location).eval()
