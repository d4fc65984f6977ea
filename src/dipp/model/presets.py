"""Named recipes (``dipp train --preset``): the model, diffusion and training configs of each, the
``--set SECTION.FIELD=VALUE`` changes to them, and a fresh model of a config's kind."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from typing import Any

import torch

from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig, StageConfig, TrainConfig
from dipp.model.regressor import PotentialRegressor
from dipp.model.topodiff import TopoDiff
from dipp.validation import Fields, InputError, check_field_type

PRESETS = ("paper", "cpu", "cpu-layout", "cpu-paper", "cpu-concat", "regress-cpu", "regress-layout-cpu")


def preset_configs(name: str) -> tuple[ModelConfig | RegressorConfig, DiffusionConfig, TrainConfig]:
    """Model, diffusion and training configs of a preset:

    - ``paper``: the paper's layout at GPU size (Sec. IV-C, V-C);
    - ``cpu-paper``: the paper's layout at a 2-core CPU's size (the map reaches the UNet through the
      ResNet vector and cross-attention only; epsilon prediction);
    - ``cpu``: the CPU recipe (docs/model-recipe.md): map and goal planes stacked onto the UNet input,
      x0 prediction, 48 x 48, half of each batch at the last timestep;
    - ``cpu-layout``: the cpu recipe that also imagines the layout (``ModelConfig.layout``: room
      classes and every goal's U_nav; docs/model-recipe.md says which way and why);
    - ``cpu-concat``: cpu-paper with the map stacked onto the UNet input (the first side experiment);
    - ``regress-cpu``: the regression twin (dipp.model.regressor) on the Stage-2 objective;
    - ``regress-layout-cpu``: the twin that also imagines the layout (room classes and every goal's
      U_nav, trained beside the fields), with a fifth level for the reach a layout needs
      (docs/model-recipe.md).
    """
    if name == "paper":
        return ModelConfig.paper(), DiffusionConfig(), TrainConfig.paper()
    if name == "cpu":
        return ModelConfig.cpu(), DiffusionConfig.cpu(), TrainConfig.cpu_recipe()
    if name == "cpu-layout":
        return ModelConfig.cpu_layout(), DiffusionConfig.cpu(), TrainConfig.cpu_recipe()
    if name == "cpu-paper":
        return ModelConfig.cpu_paper(), DiffusionConfig(), TrainConfig.cpu()
    if name == "cpu-concat":
        return dataclasses.replace(ModelConfig.cpu_paper(), map_concat=True), DiffusionConfig(), TrainConfig.cpu()
    if name == "regress-cpu":
        return RegressorConfig(), DiffusionConfig(), TrainConfig.regression_cpu()
    if name == "regress-layout-cpu":
        return RegressorConfig.layout_cpu(), DiffusionConfig(), TrainConfig.regression_cpu()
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
        except ValueError:  # not JSON (or an integer of thousands of digits): the text itself
            value = text
        out[path[0]] = _replace_path(out[path[0]], path[1:], value, item, path[0])
    return out


def _replace_path(cfg: Any, path: list[str], value: Any, item: str, where: str) -> Any:
    names = {f.name for f in dataclasses.fields(cfg)}
    option, where = f"--set {item!r}", f"{where}.{path[0]}"
    if path[0] not in names:
        raise InputError(option, where, f"{type(cfg).__name__} has no field {path[0]!r}")
    current = getattr(cfg, path[0])
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise InputError(option, where, "a value, not a section of fields")
        value = _replace_path(current, path[1:], value, item, where)
    elif dataclasses.is_dataclass(current):
        raise InputError(option, where, f"a section of fields; set one of them ({where}.FIELD=VALUE)")
    else:
        # the value's type first: a config made with a string for a number fails later, far from here
        check_field_type(Fields(option), value, type(cfg), path[0], where)
        if isinstance(value, list):
            value = tuple(value)
    try:
        return dataclasses.replace(cfg, **{path[0]: value})
    except (TypeError, ValueError) as e:  # the config's own checks (__post_init__)
        raise InputError(option, where, str(e)) from None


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
