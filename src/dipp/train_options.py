"""The options of a ``dipp train`` run, checked before any work: the ones that need no data
(stages, ``--init``, the step and time budgets, the run folder) and the configs the preset and the
options make, every field of the model, diffusion and training configs in its type and range. A bad
value is named with the option that gave it: ``--set 'train.learning_rate=abc': train.learning_rate:
must be a number, got 'abc'``."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig, TrainConfig, to_dict
from dipp.model.presets import apply_overrides, preset_configs, scale_epochs
from dipp.model.sampling import SAMPLERS
from dipp.validation import Fields, InputError, check_config_fields

MAX_SEED = 2**32 - 1


def check_run_options(run_dir: str | Path, stage: str | int, init: str, resume: bool, max_steps: int | None,
                      max_minutes: float | None) -> list[int]:
    """The options of a training run that need no data, checked before any work; the stages it trains."""
    stages = {"1": [1], "2": [2], "both": [1, 2]}.get(str(stage))
    if stages is None:
        raise ValueError(f"--stage must be 1, 2 or both, not {stage!r}")
    if init not in ("auto", "none") and not Path(init).exists():
        raise FileNotFoundError(f"--init {init}: no such checkpoint")
    if stages == [1, 2] and init != "auto":
        raise ValueError("--init applies to a Stage-2-only run; with --stage both Stage 2 starts from Stage 1")
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"--max-steps: must be an integer >= 1, got {max_steps!r}")
    if max_minutes is not None and not (isinstance(max_minutes, (int, float)) and math.isfinite(max_minutes)
                                        and max_minutes > 0):
        raise ValueError(f"--max-minutes: must be a finite number > 0, got {max_minutes!r}")
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(str(run_dir), "<folder>", "exists and is not a folder (--out is the run's folder)")
    if resume and not run_dir.is_dir():
        raise InputError(str(run_dir), "<folder>", "no such run to resume; leave out --resume to start a new run")
    return stages


def train_configs(preset: str, epochs_scale: float = 1.0, mixed_precision: str | None = None,
                  batch_size: int | None = None, seed: int | None = None, settings: Sequence[str] = ()
                  ) -> tuple[ModelConfig | RegressorConfig, DiffusionConfig, TrainConfig]:
    """The model, diffusion and training configs of a run: the preset's, changed by the options and
    the ``--set`` items, every field checked (types, ranges, finite numbers) before any work. A bad
    field is named with the option that set it (InputError ``OPTION: FIELD: what is wrong``)."""
    model_cfg, diffusion_cfg, train_cfg = preset_configs(preset)
    if isinstance(epochs_scale, bool) or not isinstance(epochs_scale, (int, float)) or not (
            math.isfinite(epochs_scale) and epochs_scale > 0):
        raise ValueError(f"--epochs-scale: must be a finite number > 0, got {epochs_scale!r}")
    origins = {}  # field -> the option that set it
    if epochs_scale != 1.0:
        origins.update({f"train.{s}.epochs": f"--epochs-scale {epochs_scale:g}" for s in ("stage1", "stage2")})
    train_cfg = scale_epochs(train_cfg, epochs_scale)
    overrides: dict[str, Any] = {}
    for name, value in (("mixed_precision", mixed_precision), ("batch_size", batch_size), ("seed", seed)):
        if value is not None:
            overrides[name] = value
            origins[f"train.{name}"] = f"--{name.replace('_', '-')} {value}"
    train_cfg = dataclasses.replace(train_cfg, **overrides)
    configs = {"model": model_cfg, "diffusion": diffusion_cfg, "train": train_cfg}
    for item in settings:
        configs = apply_overrides(configs, [item])  # its type is checked there, naming the item
        origins[item.partition("=")[0].strip()] = f"--set {item!r}"
    p = _OptionFields(origins, f"--preset {preset}")
    model_cfg = check_config_fields(p, _as_json(to_dict(configs["model"])), type(configs["model"]), "model")
    diffusion_cfg = check_config_fields(p, _as_json(to_dict(configs["diffusion"])), DiffusionConfig, "diffusion")
    return model_cfg, diffusion_cfg, check_train_config(p, configs["train"])


class _OptionFields(Fields):
    """The fields of a run's configs; a bad one is named with the option that set it (its preset when
    no option did)."""

    def __init__(self, origins: dict[str, str], preset: str):
        super().__init__(preset)
        self.origins = origins

    def fail(self, field: str, problem: str):
        setters = [key for key in self.origins if field == key or field.startswith((key + ".", key + "["))]
        raise InputError(self.origins[max(setters, key=len)] if setters else self.source, field, problem)


def check_train_config(p: Fields, cfg: TrainConfig) -> TrainConfig:
    """Every field of a TrainConfig in its range (``p`` names the bad one); returns the config."""
    d = _as_json(to_dict(cfg))
    for s in ("stage1", "stage2"):
        w = f"train.{s}"
        p.obj(d[s], w)
        p.integer(d[s], "epochs", w, lo=1)
        for key in ("lambda_topo", "lambda_nav"):
            p.number(d[s], key, w, lo=0.0)
        p.number(d[s], "goal_drop_prob", w, lo=0.0, hi=1.0)
        p.boolean(d[s], "mask_nav", w)
    p.number(d, "learning_rate", "train", positive=True)
    p.number(d, "weight_decay", "train", lo=0.0)
    for k, beta in enumerate(p.vec(d, "adam_betas", 2, "train", lo=0.0)):
        if beta >= 1.0:
            p.fail(f"train.adam_betas[{k}]", f"must be < 1, got {beta:g}")
    if p.number(d, "ema_decay", "train", lo=0.0) >= 1.0:
        p.fail("train.ema_decay", f"must be < 1, got {d['ema_decay']:g}")
    p.boolean(d, "ema_warmup", "train")
    p.number(d, "grad_clip_norm", "train", lo=0.0)  # 0: no clipping
    if d["snr_gamma"] is not None:
        p.number(d, "snr_gamma", "train", positive=True)
    p.number(d, "top_t_fraction", "train", lo=0.0, hi=1.0)
    p.number(d, "off_map_weight", "train", positive=True)
    p.number(d, "unseen_cell_weight", "train", positive=True)
    if d["mixed_precision"] is not None:
        p.string(d, "mixed_precision", "train", choices=("no", "fp16", "bf16"), kind="precision")
    p.integer(d, "seed", "train", lo=0, hi=MAX_SEED)
    for key in ("batch_size", "log_every_steps", "keep_checkpoints", "num_log_samples", "log_sampler_steps"):
        p.integer(d, key, "train", lo=1)
    for key in ("num_workers", "checkpoint_every_steps", "sample_every_steps"):  # 0: none, never
        p.integer(d, key, "train", lo=0)
    p.string(d, "log_sampler", "train", choices=SAMPLERS, kind="sampler")
    return cfg


def _as_json(v: Any) -> Any:
    """A config dict with its tuples as lists, as a stored config holds them."""
    if isinstance(v, dict):
        return {k: _as_json(x) for k, x in v.items()}
    return [_as_json(x) for x in v] if isinstance(v, (list, tuple)) else v
