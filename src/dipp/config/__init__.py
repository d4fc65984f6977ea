"""Typed configuration. Each paper hyperparameter lives here once, with the paper's value as the
default and a comment naming the section it comes from. Stages take the part they need.

Every config is a frozen dataclass that round-trips through plain dicts (``to_dict`` /
``from_dict``) so it can be stored beside data, checkpoints and results. The configs live in one
module per part of the pipeline (``sim``, ``stack``, ``model``, ``distributed``) and are all
importable from here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import fields
from typing import Any, TypeVar

T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config as nested plain dicts (tuples become lists), for JSON/YAML."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build ``cls`` from a dict, recursing into nested config fields; unknown keys are an error."""
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(cls(), name) if _has_defaults(cls) else None
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            kwargs[name] = from_dict(type(default), value)
        elif isinstance(default, tuple) and isinstance(value, list):
            kwargs[name] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _has_defaults(cls: type) -> bool:
    try:
        cls()
        return True
    except TypeError:
        return False


# every config, where the stages import it from (after to_dict / from_dict, which the parts use)
from dipp.config.distributed import RayConfig  # noqa: E402, F401
from dipp.config.model import (  # noqa: E402, F401
    PREDICTION_TYPES,
    DataConfig,
    DiffusionConfig,
    ModelConfig,
    RegressorConfig,
    StageConfig,
    TrainConfig,
)
from dipp.config.sim import (  # noqa: E402, F401
    BENCHMARK_VERSIONS,
    PROCGEN_PRESETS,
    BenchmarkConfig,
    GridConfig,
    LifelongConfig,
    PerceptionConfig,
    ProcgenConfig,
    SensorConfig,
    SimConfig,
    TaskConfig,
)
from dipp.config.stack import (  # noqa: E402, F401
    AgentConfig,
    DippConfig,
    EvalConfig,
    FrontierConfig,
    GraphConfig,
    MapperConfig,
    PlannerConfig,
    PotentialsConfig,
)
