"""What Topo-Diff and its regression twin share: goal handling, the stacked goal planes, and the
checkpoint plumbing of a potential model (diffusers-style ``save_pretrained`` / ``from_pretrained``)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F

from dipp.categories import CH_FIRST_CATEGORY
from dipp.config import from_dict, to_dict
from dipp.model.checkpoint import CONFIG_NAME, CheckpointError, config_differences, load_into, write_checkpoint


def goal_indices(goal: Any, batch: int, num_goals: int, device: torch.device | str = "cpu") -> torch.Tensor:
    """Goal indices as a (batch,) int64 tensor; None or -1 mean the null token (index num_goals)."""
    if goal is None:
        return torch.full((batch,), num_goals, dtype=torch.long, device=device)
    g = torch.as_tensor(goal, dtype=torch.long, device=device).reshape(-1)
    if g.numel() == 1 and batch > 1:
        g = g.expand(batch)
    if g.numel() != batch:
        raise ValueError(f"{g.numel()} goals for a batch of {batch} maps")
    g = torch.where(g < 0, torch.full_like(g, num_goals), g)
    if bool((g > num_goals).any()):
        raise ValueError(f"goal index out of range 0..{num_goals - 1} (or -1 / {num_goals} for null)")
    return g


def goal_planes(goal: torch.Tensor, num_goals: int, hw: tuple[int, int] | torch.Size) -> torch.Tensor:
    """(B,) goal indices -> (B, num_goals, H, W) one-hot planes; the null token (index num_goals) is all zeros."""
    onehot = F.one_hot(goal.long().clamp(0, num_goals), num_goals + 1)[:, :num_goals].float()
    return onehot[:, :, None, None].expand(-1, -1, *hw)


@contextmanager
def eval_mode(module: torch.nn.Module) -> Iterator[None]:
    """``module`` in eval mode for the block, back in training mode after if it was. A module already in
    eval mode is left alone: ``eval()`` walks every submodule (4-8 ms on Topo-Diff), per decision."""
    was_training = module.training
    if was_training:
        module.eval()
    try:
        yield
    finally:
        if was_training:
            module.train()


def decision_nav(config: Any, map: torch.Tensor, goal: torch.Tensor, goal_nav: torch.Tensor,
                 nav_all: torch.Tensor, room_probs: torch.Tensor) -> torch.Tensor:
    """A decision's U_nav (B, S, S) from a model's layout outputs, as ``config.nav_source`` says (the
    null goal keeps ``goal_nav``): "goal" the goal-conditioned field ``goal_nav``; "all" the goal's entry
    of ``nav_all`` (B, goals, S, S); "blend" ``goal_nav`` where the goal is marked on ``map`` (B, C, S,
    S), elsewhere that entry mixed with ``room_probs`` (B, ROOM_CLASSES, S, S) times the config's
    goal-in-room rates (scaled to 1 at the window's likeliest cell), weighted ``nav_rooms_weight``
    (``dipp.eval.layout_fields`` computes the same)."""
    if config.nav_source not in ("all", "blend"):
        return goal_nav
    real = goal < config.num_goals
    g = goal.clamp(max=config.num_goals - 1)
    rows = torch.arange(len(g), device=goal.device)
    pick = nav_all[rows, g]
    if config.nav_source == "blend":
        rates = torch.as_tensor(config.goal_room_rates, dtype=pick.dtype, device=pick.device)[g]
        rooms = torch.einsum("bk,bkhw->bhw", rates, room_probs.to(pick.dtype))
        rooms = rooms / rooms.amax(dim=(1, 2), keepdim=True).clamp(min=1e-6)
        pick = (1 - config.nav_rooms_weight) * pick + config.nav_rooms_weight * rooms
        # where the goal is marked on the map, its own field knows where it stands
        seen = map[rows, CH_FIRST_CATEGORY + g].flatten(1).amax(dim=1) > 0
        real = real & ~seen
    return torch.where(real[:, None, None], pick, goal_nav)


def stored_config(cls: type, raw: dict[str, Any], directory: Path, expected: Any = None) -> Any:
    """The ``model`` section of a checkpoint's config as ``cls``; CheckpointError when it is invalid
    or differs from ``expected`` (naming the fields)."""
    try:
        cfg = from_dict(cls, raw["model"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{directory / CONFIG_NAME}: invalid config: {e}") from None
    if expected is not None and cfg != expected:
        diffs = config_differences(to_dict(cfg), to_dict(expected))
        raise CheckpointError(f"checkpoint {directory} was made for another model config: " + "; ".join(diffs))
    return cfg


class PotentialModelMixin:
    """For a torch module with a ``config`` (num_goals) and a ``config_dict()``."""

    config: Any
    checkpoint_info: dict[str, Any]

    @property
    def null_goal(self) -> int:
        return self.config.num_goals

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())  # type: ignore[attr-defined]

    def goal_tensor(self, goal: Any, batch: int) -> torch.Tensor:
        """Goal indices as a (batch,) int64 tensor; None or -1 mean the null token."""
        return goal_indices(goal, batch, self.config.num_goals, next(self.parameters()).device)  # type: ignore

    def save_pretrained(self, directory: str | Path) -> Path:
        """Write config.json + model.safetensors (atomically) to ``directory``."""
        return write_checkpoint(Path(directory), config=self.config_dict(),  # type: ignore[attr-defined]
                                model_state=self.state_dict())  # type: ignore[attr-defined]

    def load_weights_file(self, directory: Path, name: str, raw_config: dict[str, Any] | None = None) -> None:
        """Load one weights file of a checkpoint into this model, checking every key and shape."""
        load_into(self, directory, name, raw_config)  # type: ignore[arg-type]
