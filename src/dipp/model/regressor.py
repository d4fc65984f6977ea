"""The regression twin of Topo-Diff (not in the paper; PONI's approach on DIPP's targets).

The same inputs as the diffusion model's stacked condition (the map channels on the model grid and
six goal one-hot planes, all zero for the null goal), the same outputs ([U_topo, U_nav] in [0, 1] on
the same grid), one forward pass, trained with MSE. A plain convolutional UNet: per level two 3x3
convolutions with GroupNorm and SiLU, halving by max-pooling on the way down, doubling by nearest
upsampling and a skip concatenation on the way up, a sigmoid at the end.

With ``RegressorConfig.layout_head`` it also imagines the window's layout from the same last features
(or from copies of the decoder's last levels, ``layout_own_levels``): room-class logits for every cell
(dipp.categories.ROOM_CLASSES) and every goal's U_nav at once, seen or not (``forward(..., layout=True)``,
``predict_layout``). With ``RegressorConfig.goal_marks_plane`` one more input plane holds the goal
category's own map channel (``goal_marks``).

Its checkpoints are ordinary ``dipp-checkpoint/1`` directories whose config says ``"kind":
"regression"``; ``dipp.model.load_model`` opens either kind.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from dipp.categories import CH_FIRST_CATEGORY, NUM_ROOM_CLASSES
from dipp.config import RegressorConfig, to_dict
from dipp.model.base import PotentialModelMixin, decision_nav, eval_mode, goal_planes, stored_config
from dipp.model.checkpoint import CheckpointError, load_into, loaded_info, open_checkpoint
from dipp.model.topodiff import resize_map

KIND = "regression"


def goal_marks(map: torch.Tensor, goal: torch.Tensor, num_goals: int) -> torch.Tensor:
    """(B, 1, H, W): each map's channel of its goal's category (the goal indices are the first CATEGORIES
    indices), zero for the null goal (index num_goals)."""
    real = goal < num_goals
    channel = CH_FIRST_CATEGORY + goal.clamp(max=num_goals - 1)
    planes = map[torch.arange(map.shape[0], device=map.device), channel][:, None]
    return planes * real[:, None, None, None].to(map.dtype)


def _block(c_in: int, c_out: int, groups: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1), nn.GroupNorm(groups, c_out), nn.SiLU(),
        nn.Conv2d(c_out, c_out, 3, padding=1), nn.GroupNorm(groups, c_out), nn.SiLU())


def _up(block: nn.Module, h: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
    """One decoder level: upsample to the skip's grid, concatenate it, convolve."""
    return block(torch.cat([F.interpolate(h, size=skip.shape[-2:], mode="nearest"), skip], dim=1))


class PotentialRegressor(PotentialModelMixin, nn.Module):
    """f_theta(m, g) -> [U_topo, U_nav]. ``goal`` as in TopoDiff: indices 0..5, -1 or 6 for null."""

    def __init__(self, config: RegressorConfig | None = None):
        super().__init__()
        self.config = config or RegressorConfig()
        self.checkpoint_info: dict[str, Any] = {}
        c = self.config
        widths, g = tuple(c.widths), c.norm_num_groups
        self.down = nn.ModuleList()
        c_in = c.map_channels + c.num_goals + int(c.goal_marks_plane)
        for w in widths:
            self.down.append(_block(c_in, w, g))
            c_in = w
        self.up = nn.ModuleList(_block(widths[i + 1] + widths[i], widths[i], g)
                                for i in reversed(range(len(widths) - 1)))
        self.head = nn.Conv2d(widths[0], c.field_channels, 1)
        if c.layout_own_levels:  # the last levels of the decoder again, for the layout heads alone
            self.layout_up = nn.ModuleList(_block(widths[i + 1] + widths[i], widths[i], g)
                                           for i in reversed(range(c.layout_own_levels)))
        if c.layout_head:
            self.room_head = nn.Conv2d(widths[0], NUM_ROOM_CLASSES, 1)
            self.nav_all_head = nn.Conv2d(widths[0], c.num_goals, 1)

    def forward(self, map: torch.Tensor, goal: Any, layout: bool = False) -> torch.Tensor | dict[str, torch.Tensor]:
        """Fields (B, 2, S, S) in [0, 1] for maps (B, C, S, S) on the model grid and goals (B,). With
        ``layout`` (a model with layout heads), a dict: ``fields``, ``room_logits`` (B, ROOM_CLASSES, S, S)
        and ``nav_all`` (B, goals, S, S) in [0, 1]."""
        h, h_layout = self._decode(map, goal, layout)
        fields = torch.sigmoid(self.head(h))
        if not layout:
            return fields
        h_all = h_layout if self.config.rooms_train_shared else h  # kept apart, the rooms alone read their own
        return {"fields": fields, "room_logits": self.room_head(h_layout),
                "nav_all": torch.sigmoid(self.nav_all_head(h_all))}

    def decision_fields(self, map: torch.Tensor, goal: Any) -> dict[str, torch.Tensor]:
        """What a decision reads, in one pass: ``fields`` [U_topo, U_nav] with U_nav from
        ``RegressorConfig.nav_source`` (the null goal keeps the goal head's; "blend" as
        ``dipp model layout-fields`` computes it), and with layout heads
        ``room_logits`` and ``nav_all`` too."""
        if not self.config.layout_head:
            return {"fields": self(map, goal)}
        out = self(map, goal, layout=True)
        nav = decision_nav(self.config, map, self.goal_tensor(goal, map.shape[0]), out["fields"][:, 1],
                           out["nav_all"], torch.softmax(out["room_logits"].float(), dim=1))
        out["fields"] = torch.stack([out["fields"][:, 0], nav], dim=1)
        return out

    def features(self, map: torch.Tensor, goal: Any) -> torch.Tensor:
        """The last level's features (B, widths[0], S, S), which the field head reads (and the layout
        heads, unless ``RegressorConfig.layout_own_levels`` gives them a copy of their own)."""
        return self._decode(map, goal, False)[0]

    def _decode(self, map: torch.Tensor, goal: Any, layout: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(the field head's features, the layout heads' features or None without ``layout``)."""
        if map.ndim != 4 or map.shape[1] != self.config.map_channels:
            raise ValueError(f"map must be (B, {self.config.map_channels}, H, W), got {tuple(map.shape)}")
        if layout and not self.config.layout_head:
            raise ValueError("this model has no layout heads (RegressorConfig.layout_head is off)")
        g = self.goal_tensor(goal, map.shape[0])
        parts = [map, goal_planes(g, self.config.num_goals, map.shape[-2:]).to(map.dtype)]
        if self.config.goal_marks_plane:
            parts.append(goal_marks(map, g, self.config.num_goals))
        h = torch.cat(parts, dim=1)
        skips = []
        for i, block in enumerate(self.down):
            h = block(h if i == 0 else F.max_pool2d(h, 2))
            skips.append(h)
        ups = list(zip(self.up, reversed(skips[:-1])))
        split = len(ups) - self.config.layout_own_levels
        for block, skip in ups[:split]:
            h = _up(block, h, skip)
        h_layout = h
        for block, skip in ups[split:]:
            h = _up(block, h, skip)
        if not layout:
            return h, None
        if not self.config.layout_own_levels:
            return h, h
        shared = self.config.rooms_train_shared
        h_layout = h_layout if shared else h_layout.detach()
        for block, (_, skip) in zip(self.layout_up, ups[split:]):
            h_layout = _up(block, h_layout, skip if shared else skip.detach())
        return h, h_layout

    @torch.inference_mode()
    def predict(self, map: Any, goal: Any = None) -> torch.Tensor:
        """Fields (B, 2, S, S) for maps (B, C, H, W) at any size (resized as TopoDiff's are), in eval mode;
        U_nav as ``RegressorConfig.nav_source`` says."""
        return self._predict(map, goal)["fields"].float()

    @torch.inference_mode()
    def predict_layout(self, map: Any, goal: Any = None) -> dict[str, torch.Tensor]:
        """One forward pass in eval mode: ``fields`` as ``predict``, ``rooms`` the room-class probabilities
        (B, ROOM_CLASSES, S, S) and ``nav_all`` every goal's U_nav (B, goals, S, S)."""
        if not self.config.layout_head:
            raise ValueError("this model has no layout heads (RegressorConfig.layout_head is off)")
        out = self._predict(map, goal)
        return {"fields": out["fields"].float(), "rooms": torch.softmax(out["room_logits"].float(), dim=1),
                "nav_all": out["nav_all"].float()}

    def _predict(self, map: Any, goal: Any) -> dict[str, torch.Tensor]:
        m = torch.as_tensor(map, dtype=torch.float32) if not isinstance(map, torch.Tensor) else map.float()
        m = resize_map(m, self.config.input_size).to(self.head.weight.device)
        with eval_mode(self):
            return self.decision_fields(m, goal)

    # ----------------------------------------------------------------------------------- files
    def config_dict(self) -> dict[str, Any]:
        return {"kind": KIND, "model": to_dict(self.config)}

    @classmethod
    def from_pretrained(cls, path: str | Path, weights: str = "auto", config: RegressorConfig | None = None,
                        map_location: str | torch.device = "cpu") -> PotentialRegressor:
        """As TopoDiff.from_pretrained, for a regression checkpoint (or a run directory of one)."""
        directory, raw, name = open_checkpoint(Path(path), weights)
        if raw.get("kind") != KIND:
            raise CheckpointError(f"{directory} holds a {raw.get('kind', 'diffusion')} model, not a regression one")
        model = cls(stored_config(RegressorConfig, raw, directory, config))
        load_into(model, directory, name, raw)
        model.checkpoint_info = loaded_info(directory, name, raw)
        return model.to(map_location).eval()
