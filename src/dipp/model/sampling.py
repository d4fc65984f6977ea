"""Inference: DDPM / DDIM / DPM-Solver++ with classifier-free guidance (paper Sec. IV-A, IV-D-b, V-C).

The map is encoded once per decision (it does not depend on t); then every denoising step runs the
conditional and the null-goal branch in ONE batched UNet forward (batch 2B) and combines them as
eps = eps_null + w * (eps_cond - eps_null), so w = 1 is the conditional branch and w = 0 the null one.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler
from tqdm.auto import tqdm

from dipp.categories import NUM_ROOM_CLASSES
from dipp.config import DiffusionConfig
from dipp.model.base import decision_nav, eval_mode
from dipp.model.topodiff import TopoDiff, resize_field, resize_map
from dipp.seeding import derive_seed

SAMPLERS = ("ddpm", "ddim", "dpm++")


def make_scheduler(sampler: str, cfg: DiffusionConfig) -> Any:
    """A fresh diffusers scheduler on the training schedule (1000 steps, linear betas 1e-4..0.02)."""
    common = dict(num_train_timesteps=cfg.num_train_timesteps, beta_start=cfg.beta_start, beta_end=cfg.beta_end,
                  beta_schedule=cfg.beta_schedule, prediction_type=cfg.prediction_type,
                  timestep_spacing=cfg.timestep_spacing)
    if sampler == "ddpm":
        return DDPMScheduler(**common, clip_sample=cfg.clip_sample, variance_type="fixed_small")
    if sampler == "ddim":
        return DDIMScheduler(**common, clip_sample=cfg.clip_sample, set_alpha_to_one=True)
    if sampler == "dpm++":
        # thresholding at 1.0 clips the predicted x0 to the fields' [-1, 1], as clip_sample does for
        # DDPM / DDIM: without it the first steps' x0 = (x - sigma eps) / alpha (alpha ~ 0.006 at
        # t = 999 on the linear schedule) blows up an imperfect eps and the sample ends as noise
        return DPMSolverMultistepScheduler(**common, algorithm_type="dpmsolver++", solver_order=2,
                                           thresholding=cfg.clip_sample, sample_max_value=1.0)
    raise ValueError(f"unknown sampler {sampler!r}; expected one of {', '.join(SAMPLERS)}")


def guided_eps(model: TopoDiff, x: torch.Tensor, t: torch.Tensor, context: torch.Tensor,
               guidance: float | None, spatial: torch.Tensor | None = None) -> torch.Tensor:
    """The guided prediction for x (B, ...). With guidance, ``context`` (and ``spatial``, when the model
    stacks condition channels) are [cond; null] (2B items) and both branches go through one forward
    pass; with None they are the conditional branch's only. Guidance combines whatever the network
    predicts (noise, x0 or v): each is an affine function of the other two given x_t."""
    if guidance is None:
        return model.denoise(x, t.expand(x.shape[0]), context, spatial)
    out = model.denoise(torch.cat([x, x]), t.expand(2 * x.shape[0]), context, spatial)
    cond, null = out.chunk(2)
    return null + guidance * (cond - null)


def as_map_tensor(m: Any) -> tuple[torch.Tensor, bool, bool]:
    is_numpy = not isinstance(m, torch.Tensor)
    t = torch.as_tensor(np.asarray(m, dtype=np.float32)) if is_numpy else m.float()
    batched = t.ndim == 4
    if t.ndim == 3:
        t = t[None]
    if t.ndim != 4:
        raise ValueError(f"map must be (C, H, W) or (B, C, H, W), got shape {tuple(t.shape)}")
    return t, batched, is_numpy


@torch.inference_mode()
def sample(model: TopoDiff, map: Any, goal: Any = None, sampler: str = "dpm++", steps: int | None = None,
           guidance: float | None = 7.5, seed: int = 0, out_size: int | tuple[int, int] | None = None,
           progress: bool = False, samples: int | None = None) -> tuple[Any, Any]:
    """Generate (U_topo, U_nav) in [0, 1] for map(s) and goal(s).

    map: (C, H, W) or (B, C, H, W), numpy or torch, values in [0, 1]; resized to the model's grid.
    goal: goal index / indices (0..5); None or -1 gives the null token.
    sampler: "ddpm" | "ddim" | "dpm++"; steps: default 500 for DDPM (paper Sec. V-C) and
    ``diffusion_config.fast_steps`` for the others.
    guidance: CFG scale w (paper: 7.5); None (or w = 1, which is the same field) runs the conditional
    branch alone, at half the cost.
    seed: same seed, same output; item i of a batch uses its own generator.
    samples: fields averaged per map (default ``diffusion_config.samples_per_decision``), drawn in the
    same batched call; sample 0 of item i is the one a single-sample call draws.
    out_size: output grid (default the model's input_size).
    A model that imagines the layout gives U_nav as its ``nav_source`` reads the layout (sample_layout).
    Returns arrays shaped (H', W') for one map, (B, H', W') for a batch; numpy for numpy input.
    """
    m, batched, is_numpy = as_map_tensor(map)
    out = sample_layout(model, m, goal, sampler, steps, guidance, seed, progress, samples)
    return split_fields(out["fields"], batched, is_numpy, out_size)


@torch.inference_mode()
def sample_layout(model: TopoDiff, map: Any, goal: Any = None, sampler: str = "dpm++", steps: int | None = None,
                  guidance: float | None = 7.5, seed: int = 0, progress: bool = False,
                  samples: int | None = None) -> dict[str, torch.Tensor]:
    """``sample``'s draw on the model grid, as tensors (B, ..., S, S) in [0, 1]: ``fields`` [U_topo, U_nav]
    (U_nav as ``config.nav_source`` says), and for a model that imagines the layout ``rooms`` (room-class
    probabilities) and ``nav_all`` (every goal's U_nav), each the mean over the samples. A head's layout
    is its output at the last denoising step; a generated one is the sample's layout channels (the
    room-class scores normalised to sum to 1 at each cell)."""
    cfg, mcfg = model.diffusion_config, model.config
    steps = steps or (cfg.ddpm_steps if sampler == "ddpm" else cfg.fast_steps)
    if guidance is not None and float(guidance) == 1.0:  # null + 1 (cond - null) is the conditional branch
        guidance = None
    m, _, _ = as_map_tensor(map)
    device, dtype = next(model.parameters()).device, next(model.parameters()).dtype
    size = mcfg.input_size
    m = resize_map(m, size).to(device=device, dtype=dtype)
    k = cfg.samples_per_decision if samples is None else int(samples)
    if k < 1:
        raise ValueError(f"samples must be >= 1, got {k}")
    b0 = m.shape[0]
    goal0 = model.goal_tensor(goal, b0)
    mk, goal = (m.repeat_interleave(k, 0), goal0.repeat_interleave(k, 0)) if k > 1 else (m, goal0)
    b = mk.shape[0]
    diffused = mcfg.diffused_channels
    with eval_mode(model):
        feat = model.encode_map(mk)
        g = model.goal_tensor(goal, b)
        context, spatial = model.context(feat, g), model.spatial(mk, g)
        if guidance is not None:
            null = torch.full_like(g, model.null_goal)
            context = torch.cat([context, model.context(feat, null)])
            spatial = None if spatial is None else torch.cat([spatial, model.spatial(mk, null)])
        scheduler = make_scheduler(sampler, cfg)
        scheduler.set_timesteps(steps, device=device)
        # one generator per item: a map's starting noise does not depend on its batch-mates
        gens = [torch.Generator("cpu").manual_seed(derive_seed(seed, i) if j == 0 else derive_seed(seed, i, j))
                for i in range(b0) for j in range(k)]
        # noise is drawn on the CPU so that a seed gives the same start on any device; the fields'
        # channels come first, so a model without a layout draws the same start as before one existed
        x = torch.cat([torch.randn((1, diffused, size, size), generator=gn) for gn in gens])
        x = (x * scheduler.init_noise_sigma).to(device)  # the solver state stays float32 under a half model
        head = None
        for t in tqdm(scheduler.timesteps, disable=not progress, desc=f"{sampler} {steps}", leave=False):
            x_in = scheduler.scale_model_input(x, t).to(dtype)
            eps = guided_eps(model, x_in, t.reshape(1).to(device), context, guidance, spatial).float()
            eps, head = eps[:, :diffused], eps[:, diffused:]
            x = scheduler.step(eps, t, x, generator=gens if sampler == "ddpm" else None).prev_sample
    x = x.float().cpu()
    f = mcfg.field_channels
    out = {"fields": (x[:, :f].clamp(-1, 1) + 1) / 2}
    if mcfg.layout == "head":
        head = head.float().cpu()
        out["rooms"] = torch.softmax(head[:, :NUM_ROOM_CLASSES], dim=1)
        out["nav_all"] = (head[:, NUM_ROOM_CLASSES:].clamp(-1, 1) + 1) / 2
    elif mcfg.layout == "generated":
        scores = (x[:, f:f + NUM_ROOM_CLASSES].clamp(-1, 1) + 1) / 2
        out["rooms"] = scores / scores.sum(dim=1, keepdim=True).clamp(min=1e-6)
        out["nav_all"] = (x[:, f + NUM_ROOM_CLASSES:].clamp(-1, 1) + 1) / 2
    if k > 1:
        out = {name: v.reshape(b0, k, *v.shape[1:]).mean(1) for name, v in out.items()}
    if mcfg.layout_head:
        nav = decision_nav(mcfg, m.float().cpu(), goal0.cpu(), out["fields"][:, 1], out["nav_all"], out["rooms"])
        out["fields"] = torch.stack([out["fields"][:, 0], nav], dim=1)
    return out


def split_fields(u: torch.Tensor, batched: bool, is_numpy: bool,
                 out_size: int | tuple[int, int] | None = None) -> tuple[Any, Any]:
    """(B, 2, S, S) fields in [0, 1] -> (U_topo, U_nav), resized to ``out_size``, shaped like the input."""
    if out_size is not None:
        u = resize_field(u, out_size).clamp(0, 1)
    topo, nav = u[:, 0], u[:, 1]
    if not batched:
        topo, nav = topo[0], nav[0]
    if is_numpy:
        return topo.numpy(), nav.numpy()
    return topo, nav
