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

import contextlib
import logging
import os
import random
import shutil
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
from dipp.categories import NUM_ROOM_CLASSES, ROOM_UNKNOWN
from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig, StageConfig, TrainConfig, from_dict, to_dict
from dipp.model.checkpoint import (
    EMA_WEIGHTS,
    MODEL_WEIGHTS,
    TRAIN_STATE,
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
from dipp.model.losses import LossOutput, model_loss
from dipp.model.presets import build_model
from dipp.model.regressor import PotentialRegressor
from dipp.model.sampling import make_scheduler
from dipp.model.topodiff import TopoDiff, resize_classes, resize_field, resize_map
from dipp.seeding import derive_seed
from dipp.train_options import check_run_options, train_configs
from dipp.validation import folder_lock

log = logging.getLogger("dipp.train")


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
        batch = {"map": resize_map(maps, self.size), "goal": goals,
                 "target": resize_field(targets, self.size).clamp(0, 1)}
        if all("rooms" in it for it in items):  # the dense layout targets (dipp.data.dataset)
            rooms = torch.stack([torch.as_tensor(it["rooms"], dtype=torch.long) for it in items])
            batch["rooms"] = resize_classes(rooms, self.size, NUM_ROOM_CLASSES, ROOM_UNKNOWN)
            nav_all = torch.stack([torch.as_tensor(it["nav_all"], dtype=torch.float32) for it in items])
            batch["nav_all"] = resize_field(nav_all, self.size).clamp(0, 1)
            batch["nav_known"] = torch.stack([torch.as_tensor(it["nav_known"], dtype=torch.bool) for it in items])
        return batch


class EpochSampler(Sampler[int]):
    """A shuffled order that depends only on (seed, epoch): resuming mid-epoch sees the same order.
    With ``weights`` (one per item), n draws with replacement in proportion to them instead.
    (Not named set_epoch: accelerate would call that with its own counter.)"""

    def __init__(self, n: int, seed: int, weights: np.ndarray | None = None):
        self.n, self.seed, self.epoch = n, seed, 0
        self.weights = None if weights is None else torch.as_tensor(weights, dtype=torch.float64)
        if self.weights is not None and (self.weights.shape != (n,) or not bool((self.weights >= 0).all())
                                         or not float(self.weights.sum()) > 0):
            raise ValueError(f"EpochSampler: weights must be {n} non-negative numbers, not all zero")

    def use_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self):
        g = torch.Generator().manual_seed(derive_seed(self.seed, self.epoch))
        if self.weights is not None:
            return iter(torch.multinomial(self.weights, self.n, replacement=True, generator=g).tolist())
        return iter(torch.randperm(self.n, generator=g).tolist())

    def __len__(self) -> int:
        return self.n


def load_pairs(spec: str | Path, size: int, seed: int = 0, split: str = "train", augment: bool = True,
               option: str = "--data") -> Dataset:
    """``synthetic:N`` (SyntheticPairs at the model's grid) or a split of a dataset directory
    (dipp.data.dataset; validation pairs are read without augmentation), every shard checked against
    its manifest's size and sha256 before it is returned. ``option``: the one errors name."""
    spec = str(spec)
    if spec.startswith("synthetic:"):
        from dipp.model.synthetic import SyntheticPairs

        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            raise ValueError(f"{option} {spec!r}: expected synthetic:N with an integer N") from None
        if n < 1:
            raise ValueError(f"{option} {spec!r}: N must be >= 1")
        return SyntheticPairs(n, size, seed)
    path = Path(spec)
    if not path.exists():
        raise FileNotFoundError(f"{option} {spec}: no such directory (or use synthetic:N)")
    try:
        from dipp.data.dataset import PairDataset  # the dataset stage; imported lazily
    except ImportError as e:
        raise RuntimeError(f"cannot load {spec}: dipp.data.dataset.PairDataset is not available ({e}); "
                           "use --data synthetic:N meanwhile") from None
    pairs = PairDataset(path, split=split, augment=augment, seed=seed)
    t0 = time.perf_counter()
    hashed = pairs.check_shards()  # a damaged shard is found now, not after training started
    if hashed:
        log.info("%s: %d %s shard(s) checked against the manifest in %.1f s", spec, hashed, split,
                 time.perf_counter() - t0)
    return pairs


def _draw_weights(data: Dataset, cfg: TrainConfig) -> np.ndarray | None:
    """Each training pair's draw weight under TrainConfig.off_map_weight (None: every pair once an epoch)."""
    if cfg.off_map_weight == 1.0:
        return None
    on_map = getattr(data, "goals_on_map", None)
    if on_map is None:
        raise ValueError(f"train.off_map_weight={cfg.off_map_weight} needs a dataset folder (it reads which pairs "
                         f"have their goal on the map); {type(data).__name__} cannot say")
    return np.where(on_map(), 1.0, cfg.off_map_weight)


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
    One writer per run folder: the main process (the first of a torchrun) holds the folder's lock
    (dipp.validation.folder_lock) for the call; a second training into it is refused, naming the holder.
    """
    model_cfg = model_cfg or ModelConfig()
    diffusion_cfg = diffusion_cfg or DiffusionConfig()
    train_cfg = train_cfg or TrainConfig()
    stages = check_run_options(run_dir, stage, init, resume, max_steps, max_minutes)
    if len(train_data) == 0:
        raise ValueError("the training set is empty")
    deadline = None if max_minutes is None else time.monotonic() + 60.0 * max_minutes
    run_dir = Path(run_dir)
    accelerator = accelerator or make_accelerator(train_cfg)
    with contextlib.ExitStack() as held:
        if accelerator.is_main_process:  # one writer per run folder: the process that writes the checkpoints
            held.enter_context(folder_lock(run_dir, "dipp train"))
            remove_unfinished_checkpoints(run_dir)
        accelerator.wait_for_everyone()
        return _train_stages(train_data, run_dir, stages, model_cfg, diffusion_cfg, train_cfg, init, resume, val_data,
                             max_steps, progress, accelerator, deadline)


def remove_unfinished_checkpoints(run_dir: Path) -> None:
    """What a checkpoint write killed half-way left (dipp.model.checkpoint.atomic_directory): its
    temporary folder is removed, and a previous checkpoint moved aside for the new one is put back
    when the new one never arrived. Only the holder of the run's lock may do this."""
    for parent in (run_dir, run_dir / "checkpoints"):
        if not parent.is_dir():
            continue
        for old in parent.glob(".old-*"):
            name = old.name[len(".old-"):].rsplit("-", 1)[0]
            if old.is_dir() and not (parent / name).exists():
                os.replace(old, parent / name)
        for tmp in [*parent.glob(".tmp-*"), *parent.glob(".old-*")]:
            if tmp.is_dir():
                log.info("removing %s, left by a checkpoint write that did not finish", tmp)
                shutil.rmtree(tmp, ignore_errors=True)


def _train_stages(train_data: Dataset, run_dir: Path, stages: list[int], model_cfg: ModelConfig | RegressorConfig,
                  diffusion_cfg: DiffusionConfig, train_cfg: TrainConfig, init: str, resume: bool,
                  val_data: Dataset | None, max_steps: int | None, progress: bool, accelerator: Any,
                  deadline: float | None) -> TrainResult:
    """The stages of ``train``, in a run folder no other training writes."""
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


@dataclass
class _Start:
    """Where a stage starts: the checkpoint it resumes (with its train state), or fresh weights."""

    position: _Position
    resume_from: Path | None = None  # the checkpoint resumed (its optimizer, EMA, RNG and data position)
    state: dict[str, Any] | None = None
    last_good: Path | None = None  # the newest checkpoint a divergence would fall back to
    # which curriculum the weights went through, for reports (Table III): a Stage-2 run started from
    # Stage-1 weights is "stage1+2", one from random weights "stage2-only"
    curriculum: str = "stage1"
    init_from: str | None = None
    seconds_before: float = 0.0  # training time of the weights this stage starts from (resumes and Stage 1)


def _stage_start(s: int, model: Any, run_dir: Path, model_cfg: ModelConfig | RegressorConfig,
                 diffusion_cfg: DiffusionConfig, cfg: TrainConfig, init: str, resume: bool, prev_step: int,
                 extend: Path | None, main: bool) -> _Start:
    """Find where stage ``s`` starts and load those weights into ``model``."""
    periodic = [p for p in periodic_checkpoints(run_dir) if p.name.startswith(f"stage{s}-")]
    resume_from = periodic[-1] if resume and periodic else None
    if extend is not None:  # a finished stage given more epochs: from its final, or a newer periodic one
        newer = [p for p in periodic if read_config(p).get("step", 0) > read_config(extend).get("step", 0)]
        resume_from = newer[-1] if newer else extend
    start = _Start(_Position(step=prev_step), resume_from, last_good=resume_from,
                   curriculum="stage1" if s == 1 else "stage2-only" if init == "none" else "stage1+2")
    if resume_from is not None:
        model.load_weights_file(resume_from, MODEL_WEIGHTS)
        raw = read_config(resume_from)
        start.state = st = load_train_state(resume_from)
        start.position = _Position(st["epoch"], st["batch_in_epoch"], st["step"], st["stage_step"])
        start.curriculum = raw.get("curriculum", start.curriculum)
        start.seconds_before = float(raw.get("train_seconds", 0.0))
        start.init_from = raw.get("init")
        changed = config_differences(raw.get("train", {}), to_dict(cfg), "train.")
        if changed and main:
            log.warning("resuming %s with a changed training config: %s", resume_from, "; ".join(changed))
    elif s == 2 and init != "none":
        src = stage_final(run_dir, 1) if init == "auto" else resolve_checkpoint(Path(init))
        if not (src / "config.json").is_file():
            raise CheckpointError(f"Stage 2 starts from the Stage-1 weights, but {src} does not exist; run "
                                  "--stage 1 first, pass --init PATH, or --init none for 'Only Stage 2'")
        raw = _check_compatible(src, model_cfg, diffusion_cfg)
        # live weights: fine-tuning continues training; an inference export (the shipped checkpoints)
        # holds the EMA weights only, which then are where training goes on from
        ema_only = not (src / MODEL_WEIGHTS).is_file() and (src / EMA_WEIGHTS).is_file()
        if ema_only and main:
            log.info("%s holds no live weights: training goes on from its EMA weights", src)
        model.load_weights_file(src, EMA_WEIGHTS if ema_only else MODEL_WEIGHTS, raw)
        start.position.step = int(raw.get("step", 0)) if init == "auto" else 0
        start.seconds_before = float(raw.get("train_seconds", 0.0))
        start.last_good, start.init_from = src, str(src)
        if raw.get("stage") == 2:  # continuing a Stage-2 model: it keeps its own curriculum
            start.curriculum = raw.get("curriculum", start.curriculum)
    return start


class _StageRun:
    """One stage's training loop and what it needs: data, optimizer, EMA, logging and checkpoints."""

    def __init__(self, s: int, model: Any, start: _Start, train_data: Dataset, val_data: Dataset | None,
                 run_dir: Path, model_cfg: ModelConfig | RegressorConfig, diffusion_cfg: DiffusionConfig,
                 cfg: TrainConfig, accelerator: Any):
        self.s, self.start, self.run_dir, self.cfg, self.accelerator = s, start, run_dir, cfg, accelerator
        self.model_cfg, self.val_data = model_cfg, val_data
        self.stage_cfg = cfg.stage1 if s == 1 else cfg.stage2
        self.main = accelerator.is_main_process
        self.nproc = accelerator.num_processes
        self.configs = model.config_dict() | {"train": to_dict(cfg)}
        self.t_call = time.perf_counter()
        self.sampler = EpochSampler(len(train_data), derive_seed(cfg.seed, s), _draw_weights(train_data, cfg))
        loader = DataLoader(train_data, batch_size=cfg.batch_size, sampler=self.sampler,
                            num_workers=cfg.num_workers, collate_fn=PairCollator(model_cfg.input_size,
                                                                                 model_cfg.map_channels),
                            drop_last=len(train_data) >= cfg.batch_size * self.nproc,
                            pin_memory=torch.cuda.is_available())
        optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.learning_rate, betas=tuple(cfg.adam_betas),
                                      weight_decay=cfg.weight_decay)
        self.model, self.optimizer, self.loader = accelerator.prepare(model, optimizer, loader)
        self.net: TopoDiff | PotentialRegressor = accelerator.unwrap_model(self.model)
        self.ema = EMA(self.net, cfg.ema_decay, cfg.ema_warmup)
        self.noise_scheduler = make_scheduler("ddpm", diffusion_cfg)
        self.steps_per_epoch = len(self.loader)
        self.st = start.position
        if start.state is not None:
            self._restore(start.state)
        self.writer = None
        if self.main:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(run_dir / "tb"), purge_step=self.st.step + 1 if start.resume_from else None)
        show = val_data if val_data is not None and len(val_data) else train_data
        self.log_batch = PairCollator(model_cfg.input_size, model_cfg.map_channels)(
            [show[i] for i in range(min(cfg.num_log_samples, len(show)))])

    def _restore(self, state: dict[str, Any]) -> None:
        """The resumed checkpoint's optimizer, EMA, RNG and place in the epoch (in this launch's steps)."""
        src, st, per_step = self.start.resume_from, self.st, self.cfg.batch_size * self.nproc
        ema_weights = load_weights(src, EMA_WEIGHTS, read_config(src))
        try:
            self.optimizer.load_state_dict(state["optimizer"])
            self.ema.load_state_dict(state["ema"], ema_weights)
            if "scaler" in state and self.accelerator.scaler is not None:
                self.accelerator.scaler.load_state_dict(state["scaler"])
            _set_rng_state(state["rng"])
        except (ValueError, KeyError, TypeError, IndexError, RuntimeError) as e:  # torch's, for a state of another run
            raise CheckpointError(str(src / TRAIN_STATE), "<file>", f"does not fit this run's model and optimizer "
                                  f"({type(e).__name__}: {e})") from None
        st.batch_in_epoch = _batches_done(state, per_step)
        if st.batch_in_epoch >= self.steps_per_epoch:  # the whole epoch was seen by the other launch
            st.epoch, st.batch_in_epoch = st.epoch + 1, 0
        same_batch = state.get("samples_per_step", per_step) == per_step
        if same_batch and state.get("steps_per_epoch") != self.steps_per_epoch and self.main:
            log.warning("the data changed since %s: %s batches per epoch, now %s", src,
                        state.get("steps_per_epoch"), self.steps_per_epoch)

    def save(self, path: Path, complete: bool) -> Path:
        st, cfg = self.st, self.cfg
        if self.main:
            train_state = {"optimizer": self.optimizer.state_dict(), "ema": self.ema.state_dict(), "stage": self.s,
                           "epoch": st.epoch, "batch_in_epoch": st.batch_in_epoch, "step": st.step,
                           "stage_step": st.stage_step, "steps_per_epoch": self.steps_per_epoch, "complete": complete,
                           "processes": self.nproc, "samples_per_step": cfg.batch_size * self.nproc,
                           "rng": _rng_state()}
            if self.accelerator.scaler is not None:
                train_state["scaler"] = self.accelerator.scaler.state_dict()
            seconds = self.start.seconds_before + time.perf_counter() - self.t_call
            write_checkpoint(path, config={**self.configs, "stage": self.s, "step": st.step, "epoch": st.epoch,
                                           "curriculum": self.start.curriculum, "init": self.start.init_from,
                                           "train_seconds": round(seconds, 1), "dipp_version": dipp.__version__},
                             model_state=self.net.state_dict(), ema_state=self.ema.shadow, train_state=train_state)
            others = [p for p in periodic_checkpoints(self.run_dir) if p != path]  # oldest first
            for old in others[:max(len(others) - (cfg.keep_checkpoints - 1), 0)]:
                shutil.rmtree(old, ignore_errors=True)
        self.accelerator.wait_for_everyone()
        return path

    def log_eval(self) -> None:
        """Sampled fields of the EMA weights and the val loss, to TensorBoard."""
        if self.main:
            with self.ema.applied(self.net):
                _log_images(self.writer, self.net, self.log_batch, self.cfg, self.s, self.st.step)
                if self.val_data is not None and len(self.val_data):
                    loss = _val_loss(self.net, self.val_data, self.stage_cfg, self.noise_scheduler, self.cfg,
                                     self.model_cfg, self.accelerator.device)
                    self.writer.add_scalar(f"stage{self.s}/val_loss_ema", loss, self.st.step)
        self.accelerator.wait_for_everyone()

    def update(self, batch: dict[str, torch.Tensor]) -> LossOutput:
        """One optimizer step on ``batch``; refused (TrainingDiverged) before a non-finite loss updates."""
        st, cfg, acc = self.st, self.cfg, self.accelerator
        gen = torch.Generator().manual_seed(derive_seed(cfg.seed, self.s, st.step))  # the same on every process
        self.model.train()
        out = model_loss(self.model, self.net, batch, self.stage_cfg, self.noise_scheduler, gen, cfg.snr_gamma,
                         (acc.process_index, self.nproc), cfg.top_t_fraction, cfg.unseen_cell_weight,
                         (cfg.lambda_rooms, cfg.lambda_nav_all))
        finite = torch.isfinite(out.loss.detach()).float().reshape(1)
        if self.nproc > 1:  # every process must take the same decision, or the others hang
            finite = acc.gather(finite)
        if not bool(finite.min() > 0):
            where = f"stage {self.s}, epoch {st.epoch + 1}, step {st.step + 1}"
            good = self.start.last_good
            kept = f"the last good checkpoint is {good}" if good else "no checkpoint was written yet"
            raise TrainingDiverged(f"non-finite loss ({out.loss.item()}) at {where}: training stopped "
                                   f"before the update; {kept}")
        acc.backward(out.loss)
        if acc.sync_gradients and cfg.grad_clip_norm:
            acc.clip_grad_norm_(self.model.parameters(), cfg.grad_clip_norm)
        self.optimizer.step()
        self.optimizer.zero_grad(set_to_none=True)
        self.ema.update(self.net)
        st.step += 1
        st.stage_step += 1
        st.batch_in_epoch += 1
        if st.batch_in_epoch == self.steps_per_epoch:
            st.epoch, st.batch_in_epoch = st.epoch + 1, 0
        return out

    def log_losses(self, out: LossOutput, bar: Any) -> None:
        names = ["loss", "L_topo", "L_nav"] + (["L_rooms", "L_nav_all"] if out.l_rooms is not None else [])
        parts = torch.stack([out.loss.detach(), out.l_topo.detach(), out.l_nav.detach()]
                            + ([out.l_rooms.detach(), out.l_nav_all.detach()] if out.l_rooms is not None else []))
        parts = self.accelerator.reduce(parts, "mean") if self.nproc > 1 else parts
        bar.set_postfix(loss=f"{parts[0].item():.4f}")
        if self.writer is not None:
            for name, v in zip(names, parts.tolist(), strict=True):
                self.writer.add_scalar(f"stage{self.s}/{name}", v, self.st.step)
            self.writer.add_scalar(f"stage{self.s}/ema_decay", self.ema.current_decay(), self.st.step)

    def out_of_budget(self, steps_this_call: int, max_steps: int | None, deadline: float | None) -> bool:
        if max_steps is not None and steps_this_call >= max_steps:
            return True
        if deadline is None:
            return False
        late = torch.tensor([float(time.monotonic() >= deadline)])
        return bool((self.accelerator.gather(late) if self.nproc > 1 else late).max() > 0)  # all stop together

    def run(self, max_steps: int | None, deadline: float | None, progress: bool) -> TrainResult:
        s, st, cfg, epochs = self.s, self.st, self.cfg, self.stage_cfg.epochs
        steps_this_call, ckpt = 0, self.start.resume_from
        bar = tqdm(total=epochs * self.steps_per_epoch, initial=st.epoch * self.steps_per_epoch + st.batch_in_epoch,
                   disable=not (progress and self.main), dynamic_ncols=True)
        try:
            while st.epoch < epochs:
                self.sampler.use_epoch(st.epoch)
                batches = (self.accelerator.skip_first_batches(self.loader, st.batch_in_epoch)
                           if st.batch_in_epoch else self.loader)
                bar.set_description(f"stage {s} epoch {st.epoch + 1}/{epochs}")
                for batch in batches:
                    out = self.update(batch)
                    steps_this_call += 1
                    bar.update(1)
                    if st.step % cfg.log_every_steps == 0:
                        self.log_losses(out, bar)
                    if cfg.sample_every_steps and st.step % cfg.sample_every_steps == 0:
                        self.log_eval()
                    stop = self.out_of_budget(steps_this_call, max_steps, deadline)
                    periodic = cfg.checkpoint_every_steps and st.step % cfg.checkpoint_every_steps == 0
                    if (periodic or stop) and st.epoch < epochs:  # the stage's last step is saved as the final
                        ckpt = self.start.last_good = self.save(
                            self.run_dir / "checkpoints" / f"stage{s}-step{st.step:08d}", False)
                    if stop and st.epoch < epochs:
                        return TrainResult(self.run_dir, ckpt, s, st.step, False, steps_this_call)
            self.log_eval()
            ckpt = self.save(stage_final(self.run_dir, s), True)
            if self.main:
                log.info("stage %d complete at step %d: %s", s, st.step, ckpt)
        finally:
            bar.close()
            if self.writer is not None:
                self.writer.close()
            self.accelerator.free_memory()  # drop accelerate's references to this stage's model and optimizer
        return TrainResult(self.run_dir, ckpt, s, st.step, True, steps_this_call)


def _train_stage(s: int, train_data: Dataset, val_data: Dataset | None, run_dir: Path, model_cfg: ModelConfig,
                 diffusion_cfg: DiffusionConfig, cfg: TrainConfig, init: str, resume: bool, max_steps: int | None,
                 progress: bool, accelerator: Any, prev_step: int, extend: Path | None = None,
                 deadline: float | None = None) -> TrainResult:
    torch.manual_seed(derive_seed(cfg.seed, s, 0))  # the same initial weights on every process
    model = build_model(model_cfg, diffusion_cfg)
    start = _stage_start(s, model, run_dir, model_cfg, diffusion_cfg, cfg, init, resume, prev_step, extend,
                         accelerator.is_main_process)
    return _StageRun(s, model, start, train_data, val_data, run_dir, model_cfg, diffusion_cfg, cfg,
                     accelerator).run(max_steps, deadline, progress)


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
        out = model_loss(model, model, batch, stage, noise_scheduler, gen, cfg.snr_gamma,
                         layout_weights=(cfg.lambda_rooms, cfg.lambda_nav_all))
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
    check_run_options(out, stage, init, resume, max_steps, max_minutes)
    model_cfg, diffusion_cfg, train_cfg = train_configs(preset, epochs_scale, mixed_precision, batch_size, seed,
                                                        settings)
    train_data = load_pairs(data, model_cfg.input_size, train_cfg.seed)
    val_data = None
    if val is not None:
        val_data = load_pairs(val, model_cfg.input_size, train_cfg.seed + 1, split="val", augment=False,
                              option="--val")
    elif (Path(data) / "val").is_dir():  # a dataset folder holds its own (scene-disjoint) val split
        val_data = load_pairs(data, model_cfg.input_size, train_cfg.seed + 1, split="val", augment=False)
    elif str(data).startswith("synthetic:"):
        from dipp.model.synthetic import SyntheticPairs

        val_data = SyntheticPairs(max(2, len(train_data) // 10), model_cfg.input_size, train_cfg.seed + 1)
    return train(train_data, out, model_cfg=model_cfg, diffusion_cfg=diffusion_cfg, train_cfg=train_cfg,
                 stage=stage, init=init, resume=resume, val_data=val_data, max_steps=max_steps, progress=progress,
                 max_minutes=max_minutes)
