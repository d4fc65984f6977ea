"""The training losses of both model kinds (paper Sec. IV-C, Eq. 2 and 5): per-channel MSE with the
curriculum stage's masking and goal dropout, on the noise, x0 or v for Topo-Diff (optionally
min-SNR weighted), on the fields for the regression twin; for a model that imagines the layout, the
room classes' and every goal's U_nav's terms beside them (not in the paper)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F

from dipp.categories import CH_EXPLORED, NUM_ROOM_CLASSES, ROOM_UNKNOWN
from dipp.config import StageConfig
from dipp.model.regressor import PotentialRegressor


@dataclass
class LossOutput:
    loss: torch.Tensor  # lambda_topo * L_topo + lambda_nav * L_nav (Eq. 5)
    l_topo: torch.Tensor
    l_nav: torch.Tensor  # always reported; it enters the loss only when lambda_nav > 0
    x0: torch.Tensor  # the (masked) clean fields in [-1, 1] (diffusion) or [0, 1] (regression)
    goal: torch.Tensor  # the goals fed to the model after dropout
    pred: torch.Tensor  # what the network predicted: noise, x0 or v (diffusion), the fields (regression)
    target: torch.Tensor  # what it was trained to predict
    noise: torch.Tensor | None = None  # diffusion only
    t: torch.Tensor | None = None  # diffusion only
    l_rooms: torch.Tensor | None = None  # layout heads only: room-class cross-entropy
    l_nav_all: torch.Tensor | None = None  # layout heads only: every known goal's U_nav MSE


Part = tuple[int, int]  # (this process's index, number of processes)
NO_LAYOUT_TARGETS = ("a model that imagines the layout trains on pairs with layout targets (a dataset built by "
                     "dipp dataset build); these have none")


def _draw(draw, b: int, part: Part) -> torch.Tensor:
    """``draw(n)`` for the whole global batch (n = b x processes), this process's slice of it: every
    process draws the same numbers, so the randomness of a sample depends on its place in the global
    batch, not on how many processes share it (N processes train as one with N times the batch)."""
    index, count = part
    return draw(b * count)[index * b:(index + 1) * b]


def _stage_inputs(batch: dict[str, torch.Tensor], stage: StageConfig, generator: torch.Generator,
                  null_goal: int, part: Part = (0, 1)) -> tuple[torch.Tensor, torch.Tensor]:
    """The stage's (masked) target fields in [0, 1] and the goals after dropout."""
    target, device = batch["target"], batch["target"].device
    if stage.mask_nav:
        target = target.clone()
        target[:, 1] = 0.0  # Stage 1: the nav channel of x_0 is set to zero, a potential of 0 (Sec. IV-C-2a)
    drop = _draw(lambda n: torch.rand(n, generator=generator), target.shape[0], part) < stage.goal_drop_prob
    drop = drop.to(device)
    return target, torch.where(drop, torch.full_like(batch["goal"], null_goal), batch["goal"])


def unseen_cell_weights(map_: torch.Tensor, weight: float) -> torch.Tensor | None:
    """(B, 1, H, W) loss weights of the pair grid's cells: ``weight`` where the map's explored channel
    is 0, 1 where it is not (None when ``weight`` is 1: a plain mean). The map and the fields share a
    grid (PairCollator brings both to the model's)."""
    if weight == 1.0:
        return None
    explored = (map_[:, CH_EXPLORED:CH_EXPLORED + 1] > 0).float()
    return weight - (weight - 1.0) * explored


def _weighted_loss(pred: torch.Tensor, target: torch.Tensor, stage: StageConfig,
                   weights: torch.Tensor | None = None,
                   cell_weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-channel MSE (Eq. 5), each sample weighted by ``weights`` (B,) when given; with
    ``cell_weights`` (B, 1, H, W) each sample's error is their weighted mean over its cells."""
    err = (pred - target) ** 2
    if cell_weights is None:
        per = err.mean(dim=(2, 3))  # (B, 2)
    else:
        per = (err * cell_weights).sum(dim=(2, 3)) / cell_weights.sum(dim=(2, 3))
    if weights is not None:
        per = per * weights[:, None]
    l_topo, l_nav = per[:, 0].mean(), per[:, 1].mean()
    # a zero weight drops the term, so its gradient is exactly zero (and a NaN there cannot leak in)
    terms = [w * lo for w, lo in ((stage.lambda_topo, l_topo), (stage.lambda_nav, l_nav)) if w != 0]
    if not terms:
        raise ValueError("lambda_topo and lambda_nav are both zero: nothing to train")
    return sum(terms), l_topo, l_nav  # type: ignore[return-value]


def min_snr_weights(noise_scheduler: Any, t: torch.Tensor, gamma: float, prediction_type: str) -> torch.Tensor:
    """Min-SNR-gamma weights (B,) for the given prediction type, relative to its plain MSE: the
    x0-MSE weight min(SNR, gamma) expressed for an epsilon (/ SNR) or v (/ (SNR + 1)) loss."""
    ac = noise_scheduler.alphas_cumprod.to(t.device)[t].float()
    snr = ac / (1 - ac)
    w = torch.clamp(snr, max=gamma)
    if prediction_type == "epsilon":
        return w / snr
    if prediction_type == "v_prediction":
        return w / (snr + 1)
    return w


def compute_loss(model: torch.nn.Module, batch: dict[str, torch.Tensor], stage: StageConfig, noise_scheduler: Any,
                 generator: torch.Generator, null_goal: int, snr_gamma: float | None = None,
                 part: Part = (0, 1), top_t_fraction: float = 0.0, unseen_cell_weight: float = 1.0,
                 layout_weights: tuple[float, float] | None = None, model_layout: str = "none") -> LossOutput:
    """Per-channel MSE (Eq. 2, 5) for one batch, with the stage's masking and goal dropout: on the noise
    (the paper), x0 or v as the scheduler's prediction_type says, optionally min-SNR weighted; t is
    uniform, or T-1 for a ``top_t_fraction`` of the samples (TrainConfig.top_t_fraction); the cells
    not yet explored weighted by ``unseen_cell_weight`` (TrainConfig.unseen_cell_weight). All
    random draws come from ``generator`` (CPU) so they do not depend on the device; ``part``: this
    batch is slice (index, of count) of a global batch drawn alike on every process. ``layout_weights``
    (lambda_rooms, lambda_nav_all) for a model that imagines the layout (``model_layout``, as
    ModelConfig.layout): its terms added so weighted (the every-goal fields only where the stage trains
    U_nav)."""
    target, goal = _stage_inputs(batch, stage, generator, null_goal, part)
    device = target.device
    x0 = target * 2 - 1  # the model works on fields in [-1, 1]
    fields = x0.shape[1]
    generated = layout_weights is not None and model_layout == "generated"
    if layout_weights is not None and "rooms" not in batch:
        raise ValueError(NO_LAYOUT_TARGETS)
    if generated:  # the layout is diffused with the fields: room classes one-hot, every goal's U_nav
        x0 = torch.cat([x0, layout_x0(batch, x0.dtype)], dim=1)
    b = x0.shape[0]
    noise = _draw(lambda n: torch.randn((n, *x0.shape[1:]), generator=generator), b, part)
    noise = noise.to(device=device, dtype=x0.dtype)
    steps = noise_scheduler.config.num_train_timesteps
    t = _draw(lambda n: torch.randint(0, steps, (n,), generator=generator), b, part)
    if top_t_fraction > 0:  # drawn only then, so that without it the random stream is the paper recipe's
        top = _draw(lambda n: torch.rand(n, generator=generator), b, part) < top_t_fraction
        t = torch.where(top, torch.full_like(t, steps - 1), t)
    t = t.to(device)
    x_t = noise_scheduler.add_noise(x0, noise, t)
    pred = model(x_t, t, batch["map"], goal).float()
    kind = noise_scheduler.config.prediction_type
    goal_of = {"epsilon": noise, "sample": x0}
    aim = goal_of[kind] if kind in goal_of else noise_scheduler.get_velocity(x0, noise, t)
    weights = min_snr_weights(noise_scheduler, t, snr_gamma, kind) if snr_gamma else None
    cells = unseen_cell_weights(batch["map"], unseen_cell_weight)
    loss, l_topo, l_nav = _weighted_loss(pred[:, :fields], aim[:, :fields], stage, weights, cells)
    if layout_weights is None:
        return LossOutput(loss, l_topo, l_nav, x0, goal, pred, aim, noise, t)
    if generated:
        l_rooms, l_nav_all = generated_layout_losses(pred[:, fields:], aim[:, fields:], batch)
    else:  # a head: room-class logits, and every goal's U_nav in the fields' [-1, 1]
        extra = pred[:, fields:]
        l_rooms, l_nav_all = layout_losses(extra[:, :NUM_ROOM_CLASSES], (extra[:, NUM_ROOM_CLASSES:] + 1) / 2, batch)
    w_rooms, w_nav_all = layout_weights
    loss = loss + w_rooms * l_rooms + (0.0 if stage.mask_nav else w_nav_all) * l_nav_all
    return LossOutput(loss, l_topo, l_nav, x0, goal, pred, aim, noise, t, l_rooms=l_rooms, l_nav_all=l_nav_all)


def layout_x0(batch: dict[str, torch.Tensor], dtype: torch.dtype) -> torch.Tensor:
    """A generated layout's clean channels in [-1, 1] (B, ROOM_CLASSES + goals, S, S): each cell's room
    class one-hot (all -1 where it is unknown), then every goal's U_nav (-1 where unknown, see
    ``batch["nav_known"]``): what is unknown enters x_t as a constant, and the loss skips it."""
    rooms = batch["rooms"]
    onehot = F.one_hot(rooms.clamp(0, NUM_ROOM_CLASSES), NUM_ROOM_CLASSES + 1)[..., :NUM_ROOM_CLASSES]
    onehot = onehot * (rooms != ROOM_UNKNOWN)[..., None]
    nav_all = batch["nav_all"].to(dtype) * batch["nav_known"].to(dtype)[:, :, None, None]
    return torch.cat([onehot.permute(0, 3, 1, 2).to(dtype), nav_all], dim=1) * 2 - 1


def generated_layout_losses(pred: torch.Tensor, aim: torch.Tensor, batch: dict[str, torch.Tensor]
                            ) -> tuple[torch.Tensor, torch.Tensor]:
    """A generated layout's terms, in the fields' [0, 1] units (squared errors / 4): the room classes'
    squared error summed over the classes (a Brier score) at the cells whose room is known, every goal's
    U_nav's mean squared error over the known (pair, goal) entries."""
    err = (pred.float() - aim.float()) ** 2 / 4
    known_rooms = (batch["rooms"] != ROOM_UNKNOWN).to(err.dtype)
    l_rooms = (err[:, :NUM_ROOM_CLASSES].sum(dim=1) * known_rooms).sum() / known_rooms.sum().clamp(min=1)
    known = batch["nav_known"].to(err.dtype)
    l_nav_all = (err[:, NUM_ROOM_CLASSES:].mean(dim=(2, 3)) * known).sum() / known.sum().clamp(min=1)
    return l_rooms, l_nav_all


def layout_losses(room_logits: torch.Tensor, nav_all: torch.Tensor, batch: dict[str, torch.Tensor]
                  ) -> tuple[torch.Tensor, torch.Tensor]:
    """(room-class cross-entropy over the cells whose room is known, MSE of every goal's U_nav over the
    (pair, goal) entries whose field is known: ``batch["nav_known"]``). Either is 0 with nothing known."""
    rooms = batch["rooms"]
    known_rooms = rooms != ROOM_UNKNOWN
    l_rooms = (F.cross_entropy(room_logits.float(), torch.where(known_rooms, rooms, 0), reduction="none")
               * known_rooms).sum() / known_rooms.sum().clamp(min=1)
    known = batch["nav_known"].to(nav_all.dtype)  # (B, goals)
    per = ((nav_all.float() - batch["nav_all"]) ** 2).mean(dim=(2, 3))
    l_nav_all = (per * known).sum() / known.sum().clamp(min=1)
    return l_rooms, l_nav_all


def regression_loss(model: torch.nn.Module, batch: dict[str, torch.Tensor], stage: StageConfig,
                    generator: torch.Generator, null_goal: int, part: Part = (0, 1),
                    unseen_cell_weight: float = 1.0, layout_weights: tuple[float, float] | None = None
                    ) -> LossOutput:
    """The regression twin's loss: per-channel MSE of the predicted fields (Eq. 5's weights), with the
    same stage masking, goal dropout and cell weights as the diffusion model. ``layout_weights``
    (lambda_rooms, lambda_nav_all), for a model with layout heads: their losses added so weighted
    (the every-goal fields only where the stage trains U_nav)."""
    if layout_weights is not None and "rooms" not in batch:
        raise ValueError(NO_LAYOUT_TARGETS)
    target, goal = _stage_inputs(batch, stage, generator, null_goal, part)
    out = model(batch["map"], goal, layout=True) if layout_weights is not None else None
    pred = (out["fields"] if out is not None else model(batch["map"], goal)).float()
    cells = unseen_cell_weights(batch["map"], unseen_cell_weight)
    loss, l_topo, l_nav = _weighted_loss(pred, target, stage, None, cells)
    if out is None:
        return LossOutput(loss, l_topo, l_nav, target, goal, pred, target)
    l_rooms, l_nav_all = layout_losses(out["room_logits"], out["nav_all"], batch)
    w_rooms, w_nav_all = layout_weights
    loss = loss + w_rooms * l_rooms + (0.0 if stage.mask_nav else w_nav_all) * l_nav_all
    return LossOutput(loss, l_topo, l_nav, target, goal, pred, target, l_rooms=l_rooms, l_nav_all=l_nav_all)


def model_loss(model: torch.nn.Module, net: torch.nn.Module, batch: dict[str, torch.Tensor], stage: StageConfig,
               noise_scheduler: Any, generator: torch.Generator, snr_gamma: float | None = None,
               part: Part = (0, 1), top_t_fraction: float = 0.0, unseen_cell_weight: float = 1.0,
               layout_weights: tuple[float, float] = (0.0, 0.0)) -> LossOutput:
    """The loss of either kind of model (``net`` is ``model`` unwrapped from any distributed wrapper);
    ``layout_weights`` (TrainConfig.lambda_rooms, lambda_nav_all) for a model with layout heads."""
    if isinstance(net, PotentialRegressor):
        layout = layout_weights if net.config.layout_head else None
        return regression_loss(model, batch, stage, generator, net.null_goal, part, unseen_cell_weight, layout)
    layout = net.config.layout
    return compute_loss(model, batch, stage, noise_scheduler, generator, net.null_goal, snr_gamma, part,
                        top_t_fraction, unseen_cell_weight, layout_weights if layout != "none" else None, layout)
