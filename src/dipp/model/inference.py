"""One interface over both kinds of potential model: Topo-Diff (sampled, paper Sec. IV-D-b) and the
regression twin (one forward pass). Agents, the quality command and the benchmarks go through here,
so a ``--checkpoint`` of either kind works wherever a model is asked for."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig, from_dict
from dipp.model.checkpoint import CONFIG_NAME, CheckpointError, check_weights_file, open_checkpoint, shape_problems
from dipp.model.regressor import KIND as REGRESSION
from dipp.model.regressor import PotentialRegressor
from dipp.model.sampling import SAMPLERS, as_map_tensor, make_scheduler, sample, sample_layout, split_fields
from dipp.model.topodiff import TopoDiff, resize_field
from dipp.validation import field_in_message

PotentialModel = TopoDiff | PotentialRegressor


def load_model(path: str | Path, weights: str = "auto", map_location: str | torch.device = "cpu") -> PotentialModel:
    """The model of a checkpoint (or a run's best one), whichever kind its config says it is."""
    _, raw, _ = open_checkpoint(Path(path), weights)
    cls = PotentialRegressor if raw.get("kind") == REGRESSION else TopoDiff
    return cls.from_pretrained(path, weights=weights, map_location=map_location)


def check_weights(directory: str | Path, weights: str = "auto") -> dict[str, Any]:
    """Everything about a checkpoint that can be checked without loading the weights: its files
    (``check_weights_file``: config, sha256, the config the weights were trained with), that every
    sampler takes a step with its noise schedule, and its tensor names and shapes against the model
    the config describes (built on the meta device, so a huge config allocates nothing). Returns the config."""
    raw, name, shapes = check_weights_file(Path(directory), weights)
    source = str(Path(directory) / CONFIG_NAME)
    regression = raw.get("kind") == REGRESSION
    diffusion = None if regression else from_dict(DiffusionConfig, raw["diffusion"])
    try:
        with torch.device("meta"):
            model = (PotentialRegressor(from_dict(RegressorConfig, raw["model"])) if regression
                     else TopoDiff(from_dict(ModelConfig, raw["model"]), diffusion))
    except Exception as e:  # noqa: BLE001 - diffusers raises several types for a layout it cannot build
        raise CheckpointError(source, field_in_message(str(e), raw["model"], "model"), f"describes no model that "
                              f"can be built ({type(e).__name__}: {e})") from None
    for sampler in SAMPLERS if diffusion is not None else ():  # every sampler takes one step with this schedule
        try:
            scheduler = make_scheduler(sampler, diffusion)
            scheduler.set_timesteps(2)
            x = torch.zeros(1, 1, 2, 2)
            scheduler.step(torch.zeros_like(x), scheduler.timesteps[0], x)
        except Exception as e:  # noqa: BLE001 - as above, for the schedulers
            raise CheckpointError(source, field_in_message(str(e), raw["diffusion"], "diffusion"),
                                  f"the {sampler} sampler refuses this schedule ({type(e).__name__}: {e})") from None
    problems = shape_problems({k: tuple(v.shape) for k, v in model.state_dict().items()}, shapes)
    if problems:
        raise CheckpointError(source, "model", f"does not match the weights in {name}: {problems}")
    return raw


def checkpoint_model_config(checkpoint: Any) -> ModelConfig | RegressorConfig:
    """The model config of a loaded model or of a checkpoint on disk (read without loading weights)."""
    if isinstance(checkpoint, TopoDiff | PotentialRegressor):
        return checkpoint.config
    _, raw, _ = open_checkpoint(Path(checkpoint))
    cls = RegressorConfig if raw.get("kind") == REGRESSION else ModelConfig
    try:
        return from_dict(cls, raw["model"])
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"{checkpoint}: invalid model config: {e}") from None


FROM_CHECKPOINT = "checkpoint"  # a guidance default meaning: the checkpoint's guidance_scale


def decision_setting(model: PotentialModel, sampler: str | None = None, steps: int | None = None,
                     guidance: float | None | str = FROM_CHECKPOINT, samples: int | None = None) -> dict[str, Any]:
    """How one decision asks ``model`` for its fields: what is given, the rest from the checkpoint's
    DiffusionConfig (decision_sampler, fast_steps or ddpm_steps, guidance_scale, samples_per_decision).
    The regression twin has no sampler: its setting is empty, and a setting given for it is refused
    (it would be ignored, yet recorded as if used)."""
    if not isinstance(model, TopoDiff):
        given = [(name, v) for name, v in (("sampler", sampler), ("steps", steps), ("guidance", guidance),
                                          ("samples", samples)) if v is not None and v != FROM_CHECKPOINT]
        if given:
            flags = ", ".join(f"--{name} {v}" for name, v in given)
            raise ValueError(f"{model.checkpoint_info.get('path', 'the model')}: {flags}: not for a regression "
                             "model (one forward pass, no sampler); leave them out")
        return {}
    d = model.diffusion_config
    sampler = sampler or d.decision_sampler
    return {"sampler": sampler, "steps": steps or (d.ddpm_steps if sampler == "ddpm" else d.fast_steps),
            "guidance": d.guidance_scale if guidance == FROM_CHECKPOINT else guidance,
            "samples": samples or d.samples_per_decision}


def model_kind(model: PotentialModel) -> str:
    return REGRESSION if isinstance(model, PotentialRegressor) else "diffusion"


def predict_fields(model: PotentialModel, map: Any, goal: Any = None, sampler: str = "dpm++", steps: int | None = None,
                   guidance: float | None = 7.5, seed: int = 0, out_size: int | tuple[int, int] | None = None,
                   samples: int | None = None) -> tuple[Any, Any]:
    """(U_topo, U_nav) in [0, 1] for map(s) and goal(s), as ``dipp.model.sample`` returns them. The
    sampler settings apply to a diffusion model; the regression twin ignores them (it is deterministic)."""
    if isinstance(model, TopoDiff):
        return sample(model, map, goal, sampler=sampler, steps=steps, guidance=guidance, seed=seed,
                      out_size=out_size, samples=samples)
    m, batched, is_numpy = as_map_tensor(map)
    return split_fields(model.predict(m, goal).cpu(), batched, is_numpy, out_size)


def has_layout(model: PotentialModel) -> bool:
    """Whether the model also imagines the layout (room classes and every goal's U_nav)."""
    return bool(getattr(model.config, "layout_head", False))


def predict_layout(model: PotentialModel, map: Any, goal: Any = None,
                   out_size: int | tuple[int, int] | None = None, sampler: str = "dpm++", steps: int | None = None,
                   guidance: float | None = 7.5, seed: int = 0, samples: int | None = None) -> dict[str, Any]:
    """One decision of a model that imagines the layout, for one map (C, H, W): ``topo``, ``nav`` as
    ``predict_fields``, ``rooms`` the room-class probabilities (ROOM_CLASSES, S, S) and ``nav_all``
    every goal's U_nav (goals, S, S), numpy, resized to ``out_size`` (the probabilities bilinearly).
    The sampler settings apply to a diffusion model, as in ``predict_fields``."""
    if not has_layout(model):
        raise ValueError("this model has no layout heads")
    m, _, _ = as_map_tensor(map)
    if isinstance(model, TopoDiff):
        out = sample_layout(model, m, goal, sampler=sampler, steps=steps, guidance=guidance, seed=seed,
                            samples=samples)
    else:
        out = model.predict_layout(m, goal)
    fields, rooms, nav_all = out["fields"].cpu(), out["rooms"].cpu(), out["nav_all"].cpu()
    if out_size is not None:
        fields = resize_field(fields, out_size).clamp(0, 1)
        nav_all = resize_field(nav_all, out_size).clamp(0, 1)
        hw = (out_size, out_size) if isinstance(out_size, int) else tuple(out_size)
        rooms = torch.nn.functional.interpolate(rooms, size=hw, mode="bilinear", align_corners=False)
    return {"topo": fields[0, 0].numpy(), "nav": fields[0, 1].numpy(), "rooms": rooms[0].numpy(),
            "nav_all": nav_all[0].numpy()}
