"""Two-stage curriculum training of Topo-Diff (paper Sec. IV-C-2, V-C).

Stage 1 learns the structural prior: the nav channel of x_0 is zeroed, lambda_nav = 0 and the goal is
always the null token, so the loss is L_topo alone. Stage 2 starts from the Stage-1 weights and trains
L = 0.5 L_topo + 0.5 L_nav with the goal dropped to the null token with p = 0.1 (for CFG).
``--stage 2 --init none`` trains Stage 2 from a random init: Table III's "Only Stage 2".
Stage 2 starts from the Stage-1 live weights with a fresh AdamW and a fresh EMA (warm-up included),
so the EMA that evaluation loads is an average of Stage-2 weights only; the step counter runs on.

One script for one CPU process, one GPU or many (``accelerate launch -m dipp.train ...``). A run
directory holds periodic checkpoints (``checkpoints/stage{S}-step{N}/``), each stage's final one
(``stage{S}-final/``) and TensorBoard logs (``tb/``). Randomness is re-derived from (seed, stage, step,
process) at every step and the epoch order from (seed, stage, epoch), so a resumed run repeats exactly
what the uninterrupted one would have done.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import random
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler
from tqdm.auto import tqdm

import dipp
from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig, StageConfig, TrainConfig, from_dict, to_dict
from dipp.model.checkpoint import (
    EMA_WEIGHTS,
    MODEL_WEIGHTS,
    CheckpointError,
    config_differences,
    load_train_state,
    load_weights,
    periodic_checkpoints,
    read_config,
    resolve_checkpoint,
    stage_final,
    write_checkpoint,
)
from dipp.model.ema import EMA
from dipp.model.inference import predict_fields
from dipp.model.regressor import PotentialRegressor
from dipp.model.sampling import make_scheduler
from dipp.model.topodiff import TopoDiff, resize_field, resize_map
from dipp.seeding import derive_seed

log = logging.getLogger("dipp.train")


# ----------------------------------------------------------------------------------- configuration
PRESETS = ("paper", "cpu", "cpu-paper", "cpu-concat", "regress-cpu")


def preset_configs(name: str) -> tuple[ModelConfig | RegressorConfig, DiffusionConfig, TrainConfig]:
    """Model, diffusion and training configs of a preset:

    - ``paper``: the paper's layout at GPU size (Sec. IV-C, V-C);
    - ``cpu-paper``: the paper's layout at a 2-core CPU's size (the map reaches the UNet through the
      ResNet vector and cross-attention only; epsilon prediction);
    - ``cpu``: the CPU recipe (docs/model-recipe.md): map and goal planes stacked onto the UNet input,
      x0 prediction, 48 x 48;
    - ``cpu-concat``: cpu-paper with the map stacked onto the UNet input (the first side experiment);
    - ``regress-cpu``: the regression twin (dipp.model.regressor) on the Stage-2 objective.
    """
    if name == "paper":
        return ModelConfig.paper(), DiffusionConfig(), TrainConfig.paper()
    if name == "cpu":
        return ModelConfig.cpu(), DiffusionConfig.cpu(), TrainConfig.cpu()
    if name == "cpu-paper":
        return ModelConfig.cpu_paper(), DiffusionConfig(), TrainConfig.cpu()
    if name == "cpu-concat":
        return dataclasses.replace(ModelConfig.cpu_paper(), map_concat=True), DiffusionConfig(), TrainConfig.cpu()
    if name == "regress-cpu":
        return RegressorConfig(), DiffusionConfig(), TrainConfig.regression_cpu()
    raise ValueError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}")


def apply_overrides(configs: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """``SECTION.FIELD=VALUE`` overrides (``--set``) applied to {"model": .., "diffusion": .., "train": ..}
    configs; VALUE is read as JSON (``true``, ``3e-4``, ``[32, 64]``, ``"sample"``) or else as a string;
    nested fields take more dots (``train.stage2.epochs=3``). An unknown section or field is an error."""
    out = dict(configs)
    for item in overrides:
        key, sep, text = item.partition("=")
        path = key.strip().split(".")
        if not sep or len(path) < 2 or path[0] not in out:
            raise ValueError(f"--set {item!r}: expected SECTION.FIELD=VALUE with SECTION one of {', '.join(out)}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        out[path[0]] = _replace_path(out[path[0]], path[1:], value, item)
    return out


def _replace_path(cfg: Any, path: list[str], value: Any, item: str) -> Any:
    names = {f.name for f in dataclasses.fields(cfg)}
    if path[0] not in names:
        raise ValueError(f"--set {item!r}: {type(cfg).__name__} has no field {path[0]!r}")
    if len(path) > 1:
        value = _replace_path(getattr(cfg, path[0]), path[1:], value, item)
    elif isinstance(value, list):
        value = tuple(value)
    try:
        return dataclasses.replace(cfg, **{path[0]: value})
    except (TypeError, ValueError) as e:
        raise ValueError(f"--set {item!r}: {e}") from None


def build_model(model_cfg: ModelConfig | RegressorConfig, diffusion_cfg: DiffusionConfig) -> torch.nn.Module:
    """A fresh model of the config's kind: Topo-Diff, or the regression twin for a RegressorConfig."""
    if isinstance(model_cfg, RegressorConfig):
        return PotentialRegressor(model_cfg)
    return TopoDiff(model_cfg, diffusion_cfg)


def scale_epochs(cfg: TrainConfig, factor: float) -> TrainConfig:
    """Both stages' epochs times ``factor`` (at least 1 each), for short runs."""
    if factor <= 0:
        raise ValueError(f"epochs scale must be positive, got {factor}")

    def scaled(s: StageConfig) -> StageConfig:
        return dataclasses.replace(s, epochs=max(1, round(s.epochs * factor)))

    return dataclasses.replace(cfg, stage1=scaled(cfg.stage1), stage2=scaled(cfg.stage2))


# -------------------------------------------------------------------------------------------- data
class PairCollator:
    """Stacks dataset items ({"map", "goal", "target"}; extra keys ignored) and resizes them to the
    model grid. Runs in the DataLoader workers, so resizing costs the training loop nothing."""

    def __init__(self, size: int, map_channels: int):
        self.size, self.map_channels = size, map_channels

    def __call__(self, items: Sequence[dict[str, Any]]) -> dict[str, torch.Tensor]:
        maps = torch.stack([torch.as_tensor(it["map"], dtype=torch.float32) for it in items])
        targets = torch.stack([torch.as_tensor(it["target"], dtype=torch.float32) for it in items])
        goals = torch.stack([torch.as_tensor(it["goal"], dtype=torch.long).reshape(()) for it in items])
        if maps.shape[1] != self.map_channels or targets.shape[1] != 2:
            raise ValueError(f"pairs must have map (C={self.map_channels}, H, W) and target (2, H, W); got "
                             f"{tuple(maps.shape[1:])} and {tuple(targets.shape[1:])}")
        return {"map": resize_map(maps, self.size), "goal": goals,
                "target": resize_field(targets, self.size).clamp(0, 1)}


class EpochSampler(Sampler[int]):
    """A shuffled order that depends only on (seed, epoch): resuming mid-epoch sees the same order.
    (Not named set_epoch: accelerate would call that with its own counter.)"""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self.epoch = n, seed, 0

    def use_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self):
        g = torch.Generator().manual_seed(derive_seed(self.seed, self.epoch))
        return iter(torch.randperm(self.n, generator=g).tolist())

    def __len__(self) -> int:
        return self.n


def load_pairs(spec: str | Path, size: int, seed: int = 0, split: str = "train", augment: bool = True) -> Dataset:
    """``synthetic:N`` (SyntheticPairs at the model's grid) or a split of a dataset directory
    (dipp.data.dataset; validation pairs are read without augmentation)."""
    spec = str(spec)
    if spec.startswith("synthetic:"):
        from dipp.model.synthetic import SyntheticPairs

        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"--data {spec!r}: expected synthetic:N with an integer N") from None
        return SyntheticPairs(n, size, seed)
    path = Path(spec)
    if not path.exists():
        raise FileNotFoundError(f"--data {spec}: no such directory (or use synthetic:N)")
    try:
        from dipp.data.dataset import PairDataset  # the dataset stage; imported lazily
    except ImportError as e:
        raise RuntimeError(f"cannot load {spec}: dipp.data.dataset.PairDataset is not available ({e}); "
                           "use --data synthetic:N meanwhile") from None
    return PairDataset(path, split=split, augment=augment, seed=seed)


# -------------------------------------------------------------------------------------------- loss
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


Part = tuple[int, int]  # (this process's index, number of processes)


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


def _weighted_loss(pred: torch.Tensor, target: torch.Tensor, stage: StageConfig,
                   weights: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-channel MSE (Eq. 5), each sample weighted by ``weights`` (B,) when given."""
    per = ((pred - target) ** 2).mean(dim=(2, 3))  # (B, 2)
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
                 part: Part = (0, 1)) -> LossOutput:
    """Per-channel MSE (Eq. 2, 5) for one batch, with the stage's masking and goal dropout: on the noise
    (the paper), x0 or v as the scheduler's prediction_type says, optionally min-SNR weighted. All
    random draws come from ``generator`` (CPU) so they do not depend on the device; ``part``: this
    batch is slice (index, of count) of a global batch drawn alike on every process."""
    target, goal = _stage_inputs(batch, stage, generator, null_goal, part)
    device = target.device
    x0 = target * 2 - 1  # the model works on fields in [-1, 1]
    b = x0.shape[0]
    noise = _draw(lambda n: torch.randn((n, *x0.shape[1:]), generator=generator), b, part)
    noise = noise.to(device=device, dtype=x0.dtype)
    steps = noise_scheduler.config.num_train_timesteps
    t = _draw(lambda n: torch.randint(0, steps, (n,), generator=generator), b, part).to(device)
    x_t = noise_scheduler.add_noise(x0, noise, t)
    pred = model(x_t, t, batch["map"], goal).float()
    kind = noise_scheduler.config.prediction_type
    goal_of = {"epsilon": noise, "sample": x0}
    aim = goal_of[kind] if kind in goal_of else noise_scheduler.get_velocity(x0, noise, t)
    weights = min_snr_weights(noise_scheduler, t, snr_gamma, kind) if snr_gamma else None
    loss, l_topo, l_nav = _weighted_loss(pred, aim, stage, weights)
    return LossOutput(loss, l_topo, l_nav, x0, goal, pred, aim, noise, t)


def regression_loss(model: torch.nn.Module, batch: dict[str, torch.Tensor], stage: StageConfig,
                    generator: torch.Generator, null_goal: int, part: Part = (0, 1)) -> LossOutput:
    """The regression twin's loss: per-channel MSE of the predicted fields (Eq. 5's weights), with the
    same stage masking and goal dropout as the diffusion model."""
    target, goal = _stage_inputs(batch, stage, generator, null_goal, part)
    pred = model(batch["map"], goal).float()
    loss, l_topo, l_nav = _weighted_loss(pred, target, stage)
    return LossOutput(loss, l_topo, l_nav, target, goal, pred, target)


def model_loss(model: torch.nn.Module, net: torch.nn.Module, batch: dict[str, torch.Tensor], stage: StageConfig,
               noise_scheduler: Any, generator: torch.Generator, snr_gamma: float | None = None,
               part: Part = (0, 1)) -> LossOutput:
    """The loss of either kind of model (``net`` is ``model`` unwrapped from any distributed wrapper)."""
    if isinstance(net, PotentialRegressor):
        return regression_loss(model, batch, stage, generator, net.null_goal, part)
    return compute_loss(model, batch, stage, noise_scheduler, generator, net.null_goal, snr_gamma, part)


# ------------------------------------------------------------------------------------------- train
class TrainingDiverged(RuntimeError):
    """A non-finite loss; the weights were not updated with it and the last checkpoint is intact."""


@dataclass
class TrainResult:
    run_dir: Path
    checkpoint: Path | None  # the last checkpoint written (or found complete)
    stage: int
    step: int  # global optimizer steps, counted across the stages of the run
    completed: bool  # False when max_steps stopped the run early
    steps_this_call: int = 0


def _rng_state() -> dict[str, Any]:
    np_state = np.random.get_state()
    state = {"torch": torch.get_rng_state(), "python": random.getstate(),
             "numpy": [np_state[0], np_state[1].tolist(), *np_state[2:]]}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    n = state["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), *n[2:]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _check_compatible(directory: Path, model_cfg: ModelConfig | RegressorConfig,
                      diffusion_cfg: DiffusionConfig) -> dict[str, Any]:
    raw = read_config(directory)
    regression = isinstance(model_cfg, RegressorConfig)
    if (raw.get("kind") == "regression") != regression:
        raise CheckpointError(f"checkpoint {directory} holds a {raw.get('kind', 'diffusion')} model; this run "
                              f"trains a {'regression' if regression else 'diffusion'} one")
    # through the dataclasses first: a field added since the checkpoint was written takes its default
    try:
        stored_model = from_dict(type(model_cfg), raw["model"])
        diffs = config_differences(to_dict(stored_model), to_dict(model_cfg), "model.")
        if not regression:
            stored_diffusion = from_dict(DiffusionConfig, raw["diffusion"])
            diffs += config_differences(to_dict(stored_diffusion), to_dict(diffusion_cfg), "diffusion.")
    except (TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {directory}: invalid config: {e}") from None
    if diffs:
        raise CheckpointError(f"checkpoint {directory} was made with another config: " + "; ".join(diffs))
    return raw


def _render_map(m: np.ndarray) -> np.ndarray:
    """(C, S, S) map -> (S, S, 3): explored light, obstacles dark, goal categories red, agent green."""
    from dipp.categories import CH_CURRENT, CH_EXPLORED, CH_FIRST_CATEGORY, CH_OBSTACLE, NUM_GOALS

    rgb = np.repeat((0.15 + 0.6 * m[CH_EXPLORED] - 0.5 * m[CH_OBSTACLE])[..., None], 3, axis=2)
    goals = m[CH_FIRST_CATEGORY:CH_FIRST_CATEGORY + NUM_GOALS].max(0)
    rgb[goals > 0] = (1.0, 0.2, 0.2)
    rgb[m[CH_CURRENT] > 0] = (0.2, 1.0, 0.2)
    return rgb.clip(0, 1)


def _log_images(writer: Any, model: TopoDiff | PotentialRegressor, batch: dict[str, torch.Tensor], cfg: TrainConfig,
                stage: int, step: int) -> None:
    """One row per pair: map | U_topo target | predicted U_topo | U_nav target | predicted U_nav."""
    goals = None if stage == 1 else batch["goal"]  # Stage 1 never sees a goal
    guidance = None if stage == 1 or isinstance(model, PotentialRegressor) else model.diffusion_config.guidance_scale
    topo, nav = predict_fields(model, batch["map"], goals, sampler=cfg.log_sampler, steps=cfg.log_sampler_steps,
                               guidance=guidance, seed=cfg.seed)
    rows = []
    for i in range(batch["map"].shape[0]):
        gt = batch["target"][i].numpy()
        panels = [_render_map(batch["map"][i].numpy())] + [np.repeat(f[..., None], 3, axis=2) for f in
                                                           (gt[0], topo[i].numpy(), gt[1], nav[i].numpy())]
        rows.append(np.concatenate([np.pad(p, ((1, 1), (1, 1), (0, 0)), constant_values=1.0) for p in panels], 1))
    writer.add_image("samples/map_topoGT_topo_navGT_nav", np.concatenate(rows, 0), step, dataformats="HWC")


@dataclass
class _Position:
    """Where a stage's loop is: what a checkpoint must record to resume it."""

    epoch: int = 0  # epochs completed
    batch_in_epoch: int = 0  # batches of the current epoch done
    step: int = 0  # global optimizer steps (across stages)
    stage_step: int = 0  # optimizer steps within this stage


def make_accelerator(cfg: TrainConfig) -> Any:
    """The accelerator for this launch. Without a GPU it is asked for the CPU explicitly: only then does
    accelerate see a torchrun / ``accelerate launch`` of N processes as N ranks (gloo) instead of N
    separate single-process runs."""
    from accelerate import Accelerator

    return Accelerator(mixed_precision=cfg.mixed_precision, cpu=not torch.cuda.is_available())


def train(train_data: Dataset, run_dir: str | Path, *, model_cfg: ModelConfig | None = None,
          diffusion_cfg: DiffusionConfig | None = None, train_cfg: TrainConfig | None = None,
          stage: str | int = "both", init: str = "auto", resume: bool = False, val_data: Dataset | None = None,
          max_steps: int | None = None, progress: bool = True, accelerator: Any = None,
          max_minutes: float | None = None) -> TrainResult:
    """Run the curriculum's stage 1, 2 or both into ``run_dir``.

    init (where Stage 2 starts when it is not resumed): "auto" = this run's Stage-1 final checkpoint,
    "none" = random weights (Table III's "Only Stage 2"), or a path to a checkpoint (its live weights).
    resume: continue from the latest checkpoint (step counter, EMA, optimizer, data order).
    max_steps: stop after this many optimizer steps of this call, writing a checkpoint (a step budget).
    max_minutes: stop once this call has trained this long (wall clock), writing a checkpoint. Every
    checkpoint records ``train_seconds``, the run's training time over all calls, for model cards.
    """
    model_cfg = model_cfg or ModelConfig()
    diffusion_cfg = diffusion_cfg or DiffusionConfig()
    train_cfg = train_cfg or TrainConfig()
    stages = {"1": [1], "2": [2], "both": [1, 2]}.get(str(stage))
    if stages is None:
        raise ValueError(f"stage must be 1, 2 or 'both', not {stage!r}")
    if init not in ("auto", "none") and not Path(init).exists():
        raise FileNotFoundError(f"--init {init}: no such checkpoint")
    if stages == [1, 2] and init != "auto":
        raise ValueError("--init applies to a Stage-2-only run; with --stage both Stage 2 starts from Stage 1")
    if len(train_data) == 0:
        raise ValueError("the training set is empty")
    if max_minutes is not None and not max_minutes > 0:
        raise ValueError(f"max_minutes must be > 0, got {max_minutes}")
    deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
    run_dir = Path(run_dir)
    accelerator = accelerator or make_accelerator(train_cfg)

    # refuse to mix a new run into an old one
    for s in stages:
        found = [p for p in periodic_checkpoints(run_dir) if p.name.startswith(f"stage{s}-")]
        if stage_final(run_dir, s).exists():
            found.append(stage_final(run_dir, s))
        if found and not resume:
            raise FileExistsError(f"{run_dir} already holds Stage-{s} checkpoints ({found[-1].name}); "
                                  "pass --resume to continue it or choose another --out")
        for p in found:
            _check_compatible(p, model_cfg, diffusion_cfg)

    result = TrainResult(run_dir, None, stages[0], 0, True)
    steps_left, done = max_steps, 0
    for s in stages:
        if steps_left is not None and steps_left <= 0:
            result.completed = False  # the budget ran out between two stages
            break
        final = stage_final(run_dir, s)
        extend = None
        if resume and final.exists():
            fin = read_config(final)
            wanted = (train_cfg.stage1 if s == 1 else train_cfg.stage2).epochs
            if int(fin.get("epoch", 0)) >= wanted:
                result = TrainResult(run_dir, final, s, int(fin.get("step", 0)), True)
                continue
            # more epochs than the finished stage ran (a larger --epochs-scale): continue it, unless a
            # later stage already started from it (that one would then rest on the shorter stage)
            for later in (t for t in (1, 2) if t > s):
                if stage_final(run_dir, later).exists() or any(
                        p.name.startswith(f"stage{later}-") for p in periodic_checkpoints(run_dir)):
                    raise ValueError(
                        f"{run_dir}: Stage {s} ran {fin.get('epoch')} of the {wanted} epochs now asked for, but "
                        f"Stage {later} already started from it; extend Stage {s} in a new run (--stage {s} "
                        f"--init is for Stage 2) or keep the epochs")
            extend = final
        result = _train_stage(s, train_data, val_data, run_dir, model_cfg, diffusion_cfg, train_cfg, init, resume,
                              steps_left, progress, accelerator, result.step, extend, deadline)
        done += result.steps_this_call
        if not result.completed:
            break
        if steps_left is not None:
            steps_left -= result.steps_this_call
    result.steps_this_call = done
    accelerator.wait_for_everyone()
    return result


def _train_stage(s: int, train_data: Dataset, val_data: Dataset | None, run_dir: Path, model_cfg: ModelConfig,
                 diffusion_cfg: DiffusionConfig, cfg: TrainConfig, init: str, resume: bool, max_steps: int | None,
                 progress: bool, accelerator: Any, prev_step: int, extend: Path | None = None,
                 deadline: float | None = None) -> TrainResult:
    stage_cfg = cfg.stage1 if s == 1 else cfg.stage2
    main = accelerator.is_main_process
    configs = build_model(model_cfg, diffusion_cfg).config_dict() | {"train": to_dict(cfg)}
    torch.manual_seed(derive_seed(cfg.seed, s, 0))  # the same initial weights on every process
    model = build_model(model_cfg, diffusion_cfg)

    periodic = [p for p in periodic_checkpoints(run_dir) if p.name.startswith(f"stage{s}-")]
    resume_from = periodic[-1] if resume and periodic else None
    if extend is not None:  # a finished stage given more epochs: from its final, or a newer periodic one
        newer = [p for p in periodic if read_config(p).get("step", 0) > read_config(extend).get("step", 0)]
        resume_from = newer[-1] if newer else extend
    t_call = time.perf_counter()
    state, st = None, _Position(step=prev_step)
    seconds_before = 0.0  # training time of the weights this stage starts from (resumes and Stage 1)
    last_good: Path | None = resume_from
    # which curriculum the weights went through, for reports (Table III): a Stage-2 run started from
    # Stage-1 weights is "stage1+2", one from random weights "stage2-only"
    curriculum = "stage1" if s == 1 else "stage2-only" if init == "none" else "stage1+2"
    init_from = None
    if resume_from is not None:
        model.load_weights_file(resume_from, MODEL_WEIGHTS)
        state = load_train_state(resume_from)
        st = _Position(state["epoch"], state["batch_in_epoch"], state["step"], state["stage_step"])
        curriculum = read_config(resume_from).get("curriculum", curriculum)
        seconds_before = float(read_config(resume_from).get("train_seconds", 0.0))
        init_from = read_config(resume_from).get("init")
        stored = read_config(resume_from).get("train", {})
        changed = config_differences(stored, to_dict(cfg), "train.")
        if changed and main:
            log.warning("resuming %s with a changed training config: %s", resume_from, "; ".join(changed))
    elif s == 2 and init != "none":
        src = stage_final(run_dir, 1) if init == "auto" else resolve_checkpoint(Path(init))
        if not (src / "config.json").is_file():
            raise CheckpointError(f"Stage 2 starts from the Stage-1 weights, but {src} does not exist; run "
                                  "--stage 1 first, pass --init PATH, or --init none for 'Only Stage 2'")
        raw = _check_compatible(src, model_cfg, diffusion_cfg)
        model.load_weights_file(src, MODEL_WEIGHTS, raw)  # live weights: fine-tuning continues training
        st.step = int(raw.get("step", 0)) if init == "auto" else 0
        seconds_before = float(raw.get("train_seconds", 0.0))
        last_good = src
        init_from = str(src)
        if raw.get("stage") == 2:  # continuing a Stage-2 model: it keeps its own curriculum
            curriculum = raw.get("curriculum", curriculum)

    sampler = EpochSampler(len(train_data), derive_seed(cfg.seed, s))
    nproc = accelerator.num_processes
    loader = DataLoader(train_data, batch_size=cfg.batch_size, sampler=sampler, num_workers=cfg.num_workers,
                        collate_fn=PairCollator(model_cfg.input_size, model_cfg.map_channels),
                        drop_last=len(train_data) >= cfg.batch_size * nproc, pin_memory=torch.cuda.is_available())
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.learning_rate, betas=tuple(cfg.adam_betas),
                                  weight_decay=cfg.weight_decay)
    model, optimizer, loader = accelerator.prepare(model, optimizer, loader)
    net: TopoDiff | PotentialRegressor = accelerator.unwrap_model(model)
    ema = EMA(net, cfg.ema_decay, cfg.ema_warmup)
    if state is not None:
        optimizer.load_state_dict(state["optimizer"])
        ema.load_state_dict(state["ema"], load_weights(resume_from, EMA_WEIGHTS, read_config(resume_from)))
        if "scaler" in state and accelerator.scaler is not None:
            accelerator.scaler.load_state_dict(state["scaler"])
        _set_rng_state(state["rng"])
    noise_scheduler = make_scheduler("ddpm", diffusion_cfg)
    steps_per_epoch = len(loader)
    if state is not None:
        st.batch_in_epoch = _batches_done(state, cfg.batch_size * nproc)
        if st.batch_in_epoch >= steps_per_epoch:  # the whole epoch was seen by the other launch
            st.epoch, st.batch_in_epoch = st.epoch + 1, 0
        samples = state.get("samples_per_step", cfg.batch_size * nproc)
        if samples == cfg.batch_size * nproc and state.get("steps_per_epoch") != steps_per_epoch and main:
            log.warning("the data changed since %s: %s batches per epoch, now %s", resume_from,
                        state.get("steps_per_epoch"), steps_per_epoch)

    writer = None
    if main:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"), purge_step=st.step + 1 if resume_from else None)
    show = val_data if val_data is not None and len(val_data) else train_data
    log_batch = PairCollator(model_cfg.input_size, model_cfg.map_channels)(
        [show[i] for i in range(min(cfg.num_log_samples, len(show)))])

    def save(path: Path, complete: bool) -> Path:
        if main:
            train_state = {"optimizer": optimizer.state_dict(), "ema": ema.state_dict(), "stage": s,
                           "epoch": st.epoch, "batch_in_epoch": st.batch_in_epoch, "step": st.step,
                           "stage_step": st.stage_step, "steps_per_epoch": steps_per_epoch, "complete": complete,
                           "processes": nproc, "samples_per_step": cfg.batch_size * nproc,
                           "rng": _rng_state()}
            if accelerator.scaler is not None:
                train_state["scaler"] = accelerator.scaler.state_dict()
            write_checkpoint(path, config={**configs, "stage": s, "step": st.step, "epoch": st.epoch,
                                           "curriculum": curriculum, "init": init_from,
                                           "train_seconds": round(seconds_before + time.perf_counter() - t_call, 1),
                                           "dipp_version": dipp.__version__},
                             model_state=net.state_dict(), ema_state=ema.shadow, train_state=train_state)
            others = [p for p in periodic_checkpoints(run_dir) if p != path]  # oldest first
            for old in others[:max(len(others) - (cfg.keep_checkpoints - 1), 0)]:
                shutil.rmtree(old, ignore_errors=True)
        accelerator.wait_for_everyone()
        return path

    def log_eval() -> None:
        if main:
            with ema.applied(net):
                _log_images(writer, net, log_batch, cfg, s, st.step)
                if val_data is not None and len(val_data):
                    writer.add_scalar(f"stage{s}/val_loss_ema", _val_loss(net, val_data, stage_cfg, noise_scheduler,
                                                                          cfg, model_cfg, accelerator.device), st.step)
        accelerator.wait_for_everyone()

    steps_this_call = 0
    ckpt: Path | None = resume_from
    bar = tqdm(total=stage_cfg.epochs * steps_per_epoch, initial=st.epoch * steps_per_epoch + st.batch_in_epoch,
               disable=not (progress and main), dynamic_ncols=True)
    try:
        while st.epoch < stage_cfg.epochs:
            sampler.use_epoch(st.epoch)
            batches = accelerator.skip_first_batches(loader, st.batch_in_epoch) if st.batch_in_epoch else loader
            bar.set_description(f"stage {s} epoch {st.epoch + 1}/{stage_cfg.epochs}")
            for batch in batches:
                gen = torch.Generator().manual_seed(derive_seed(cfg.seed, s, st.step))  # the same on every process
                model.train()
                out = model_loss(model, net, batch, stage_cfg, noise_scheduler, gen, cfg.snr_gamma,
                                 (accelerator.process_index, nproc))
                finite = torch.isfinite(out.loss.detach()).float().reshape(1)
                if nproc > 1:  # every process must take the same decision, or the others hang
                    finite = accelerator.gather(finite)
                if not bool(finite.min() > 0):
                    where = f"stage {s}, epoch {st.epoch + 1}, step {st.step + 1}"
                    kept = f"the last good checkpoint is {last_good}" if last_good else "no checkpoint was written yet"
                    raise TrainingDiverged(f"non-finite loss ({out.loss.item()}) at {where}: training stopped "
                                           f"before the update; {kept}")
                accelerator.backward(out.loss)
                if accelerator.sync_gradients and cfg.grad_clip_norm:
                    accelerator.clip_grad_norm_(model.parameters(), cfg.grad_clip_norm)
                optimizer.step()
                optimizer.zero_grad(set_to_none=True)
                ema.update(net)
                st.step += 1
                st.stage_step += 1
                st.batch_in_epoch += 1
                steps_this_call += 1
                if st.batch_in_epoch == steps_per_epoch:
                    st.epoch, st.batch_in_epoch = st.epoch + 1, 0
                bar.update(1)
                if st.step % cfg.log_every_steps == 0:
                    parts = torch.stack([out.loss.detach(), out.l_topo.detach(), out.l_nav.detach()])
                    parts = accelerator.reduce(parts, "mean") if nproc > 1 else parts
                    bar.set_postfix(loss=f"{parts[0].item():.4f}")
                    if writer is not None:
                        for name, v in zip(("loss", "L_topo", "L_nav"), parts.tolist(), strict=True):
                            writer.add_scalar(f"stage{s}/{name}", v, st.step)
                        writer.add_scalar(f"stage{s}/ema_decay", ema.current_decay(), st.step)
                if cfg.sample_every_steps and st.step % cfg.sample_every_steps == 0:
                    log_eval()
                stop = max_steps is not None and steps_this_call >= max_steps
                if deadline is not None and not stop:
                    late = torch.tensor([float(time.monotonic() >= deadline)])
                    stop = bool((accelerator.gather(late) if nproc > 1 else late).max() > 0)  # all stop together
                if (cfg.checkpoint_every_steps and st.step % cfg.checkpoint_every_steps == 0) or stop:
                    if st.epoch < stage_cfg.epochs:  # the stage's last step is saved as the final below
                        ckpt = last_good = save(run_dir / "checkpoints" / f"stage{s}-step{st.step:08d}", False)
                if stop and st.epoch < stage_cfg.epochs:
                    return TrainResult(run_dir, ckpt, s, st.step, False, steps_this_call)
        log_eval()
        ckpt = save(stage_final(run_dir, s), True)
        if main:
            log.info("stage %d complete at step %d: %s", s, st.step, ckpt)
    finally:
        bar.close()
        if writer is not None:
            writer.close()
        accelerator.free_memory()  # drop accelerate's references to this stage's model and optimizer
    return TrainResult(run_dir, ckpt, s, st.step, True, steps_this_call)


def _batches_done(state: dict[str, Any], samples_per_step: int) -> int:
    """The resumed position in the epoch, in this launch's steps: a checkpoint written by N processes
    (or with another batch) resumes into M at the same number of samples seen, rounded down (a few
    samples are seen twice rather than skipped)."""
    done = int(state["batch_in_epoch"])
    before = int(state.get("samples_per_step", samples_per_step))
    return done * before // samples_per_step


@torch.no_grad()
def _val_loss(model: TopoDiff, data: Dataset, stage: StageConfig, noise_scheduler: Any, cfg: TrainConfig,
              model_cfg: ModelConfig, device: torch.device, max_batches: int = 4) -> float:
    """Mean loss over the first few val batches with fixed noise, so curves are comparable over steps."""
    loader = DataLoader(data, batch_size=cfg.batch_size, shuffle=False,
                        collate_fn=PairCollator(model_cfg.input_size, model_cfg.map_channels))
    was_training = model.training
    model.eval()
    total, n = 0.0, 0
    for i, batch in enumerate(loader):
        if i >= max_batches:
            break
        batch = {k: v.to(device) for k, v in batch.items()}
        gen = torch.Generator().manual_seed(derive_seed(cfg.seed, i))
        out = model_loss(model, model, batch, stage, noise_scheduler, gen, cfg.snr_gamma)
        total, n = total + out.loss.item(), n + 1
    model.train(was_training)
    return total / max(n, 1)


# --------------------------------------------------------------------------------------------- CLI
def train_command(data: str, out: str, preset: str = "cpu", stage: str = "both", resume: bool = False,
                  init: str = "auto", epochs_scale: float = 1.0, val: str | None = None,
                  mixed_precision: str | None = None, batch_size: int | None = None, max_steps: int | None = None,
                  seed: int | None = None, progress: bool = True, settings: Sequence[str] = (),
                  max_minutes: float | None = None) -> TrainResult:
    """``dipp train --data DIR --out RUN [--preset paper|cpu] [--stage 1|2|both] [--resume]
    [--init none|auto|PATH] [--epochs-scale F]``. ``--data synthetic:N`` trains on SyntheticPairs.
    On --resume the preset's model config must match the run's (else CheckpointError naming the
    fields); a changed training config (e.g. another epochs scale) is logged and used. ``settings``:
    ``SECTION.FIELD=VALUE`` changes to the preset (``--set``, see apply_overrides), applied last."""
    model_cfg, diffusion_cfg, train_cfg = preset_configs(preset)
    train_cfg = scale_epochs(train_cfg, epochs_scale)
    overrides: dict[str, Any] = {}
    if mixed_precision is not None:
        overrides["mixed_precision"] = mixed_precision
    if batch_size is not None:
        overrides["batch_size"] = batch_size
    if seed is not None:
        overrides["seed"] = seed
    train_cfg = dataclasses.replace(train_cfg, **overrides)
    if settings:
        changed = apply_overrides({"model": model_cfg, "diffusion": diffusion_cfg, "train": train_cfg}, settings)
        model_cfg, diffusion_cfg, train_cfg = changed["model"], changed["diffusion"], changed["train"]
    train_data = load_pairs(data, model_cfg.input_size, train_cfg.seed)
    val_data = None
    if val is not None:
        val_data = load_pairs(val, model_cfg.input_size, train_cfg.seed + 1, split="val", augment=False)
    elif (Path(data) / "val").is_dir():  # a dataset folder holds its own (scene-disjoint) val split
        val_data = load_pairs(data, model_cfg.input_size, train_cfg.seed + 1, split="val", augment=False)
    elif str(data).startswith("synthetic:"):
        from dipp.model.synthetic import SyntheticPairs

        val_data = SyntheticPairs(max(2, len(train_data) // 10), model_cfg.input_size, train_cfg.seed + 1)
    Path(out).mkdir(parents=True, exist_ok=True)
    return train(train_data, out, model_cfg=model_cfg, diffusion_cfg=diffusion_cfg, train_cfg=train_cfg,
                 stage=stage, init=init, resume=resume, val_data=val_data, max_steps=max_steps, progress=progress,
                 max_minutes=max_minutes)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m dipp.train`` / ``accelerate launch -m dipp.train`` with train_command's options."""
    p = argparse.ArgumentParser(prog="dipp-train", description=__doc__.split("\n\n")[0])
    p.add_argument("--data", required=True, help="dataset directory, or synthetic:N")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--preset", default="cpu", choices=list(PRESETS))
    p.add_argument("--stage", default="both", choices=["1", "2", "both"])
    p.add_argument("--resume", action="store_true")
    p.add_argument("--init", default="auto", help="Stage-2 start: auto | none | PATH")
    p.add_argument("--epochs-scale", type=float, default=1.0)
    p.add_argument("--val", default=None, help="validation pairs (directory or synthetic:N)")
    p.add_argument("--mixed-precision", default=None, choices=["no", "bf16", "fp16"])
    p.add_argument("--batch-size", type=int, default=None)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--max-minutes", type=float, default=None, help="stop (with a checkpoint) after this long")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change one field of the preset's model / diffusion / train config (repeatable)")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        r = train_command(a.data, a.out, a.preset, a.stage, a.resume, a.init, a.epochs_scale, a.val,
                          a.mixed_precision, a.batch_size, a.max_steps, a.seed, settings=a.set,
                          max_minutes=a.max_minutes)
    except (TrainingDiverged, CheckpointError, FileExistsError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if os.environ.get("RANK", "0") == "0":  # one summary line, not one per process
        print(json.dumps({"run_dir": str(r.run_dir), "checkpoint": str(r.checkpoint), "stage": r.stage,
                          "step": r.step, "completed": r.completed}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
