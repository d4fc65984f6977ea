"""Checkpoints: one directory per checkpoint, written atomically.

Layout (format ``dipp-checkpoint/1``)::

    config.json        format, full config (model, diffusion, train), stage/step, sha256 of each file
    model.safetensors  live weights
    ema.safetensors    EMA weights (what evaluation loads)
    train_state.pt     optimizer, EMA state, step, epoch, stage, RNG states (training runs only)

A directory is written under a temporary name beside its final place and renamed into place only when
complete, so a killed job leaves either the old checkpoint or the new one, never half of one.
A run directory holds ``checkpoints/stage{S}-step{N}/`` (periodic) and ``stage{S}-final/``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from dipp.fileio import file_sha256

FORMAT = "dipp-checkpoint/1"
CONFIG_NAME = "config.json"
MODEL_WEIGHTS = "model.safetensors"
EMA_WEIGHTS = "ema.safetensors"
TRAIN_STATE = "train_state.pt"

_PERIODIC = re.compile(r"^stage(\d)-step(\d+)$")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, corrupt, or made for another config."""


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_directory(final: Path) -> Iterator[Path]:
    """Yield a fresh temporary directory; on success it replaces ``final`` in one rename."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".tmp-{final.name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        yield tmp
        for p in tmp.iterdir():
            _fsync_file(p)
        if final.exists():
            # a directory cannot be renamed over a non-empty one: move the old aside first
            old = final.parent / f".old-{final.name}-{uuid.uuid4().hex[:8]}"
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def save_weights(state_dict: Mapping[str, torch.Tensor], path: Path) -> None:
    save_file({k: v.detach().cpu().contiguous() for k, v in state_dict.items()}, str(path),
              metadata={"format": "pt"})


def read_config(directory: Path) -> dict[str, Any]:
    """The checkpoint's config.json, checked for format."""
    directory = Path(directory)
    path = directory / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{directory} is not a checkpoint: no {CONFIG_NAME}")
    try:
        cfg = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"corrupt checkpoint config {path}: {e}") from None
    if not isinstance(cfg, dict) or cfg.get("format") != FORMAT:
        found = cfg.get("format") if isinstance(cfg, dict) else type(cfg).__name__
        raise CheckpointError(f"{path}: format {found!r}, expected {FORMAT!r}")
    # a diffusion model's config has a noise schedule; a regression one (``"kind": "regression"``) has none
    for key in ("model",) if cfg.get("kind") == "regression" else ("model", "diffusion"):
        if not isinstance(cfg.get(key), dict):
            raise CheckpointError(f"{path}: missing the {key!r} config")
    return cfg


def verify_file(directory: Path, name: str, cfg: Mapping[str, Any]) -> Path:
    """Path of ``name`` in the checkpoint after checking it exists and matches its recorded sha256."""
    path = Path(directory) / name
    if not path.is_file():
        raise CheckpointError(f"checkpoint {directory} has no {name}")
    expected = cfg.get("files", {}).get(name)
    if expected is not None and file_sha256(path) != expected:
        raise CheckpointError(f"corrupt checkpoint file {path}: sha256 differs from the one in {CONFIG_NAME}")
    return path


def load_weights(directory: Path, name: str, cfg: Mapping[str, Any]) -> dict[str, torch.Tensor]:
    path = verify_file(directory, name, cfg)
    try:
        return load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"corrupt checkpoint file {path}: {e}") from None


def open_checkpoint(path: Path, weights: str = "auto") -> tuple[Path, dict[str, Any], str]:
    """(directory, config, weights file name) of a checkpoint or a run's best one (resolve_checkpoint).
    ``weights``: "ema" (what evaluation uses), "model" (live weights) or "auto" (EMA when present)."""
    directory = resolve_checkpoint(Path(path))
    raw = read_config(directory)
    if weights == "auto":
        weights = "ema" if (directory / EMA_WEIGHTS).is_file() else "model"
    if weights not in ("ema", "model"):
        raise ValueError(f"weights must be 'ema', 'model' or 'auto', not {weights!r}")
    return directory, raw, EMA_WEIGHTS if weights == "ema" else MODEL_WEIGHTS


def load_into(model: torch.nn.Module, directory: Path, name: str, raw_config: Mapping[str, Any] | None = None) -> None:
    """Load one weights file of a checkpoint into ``model``, checking every key and shape."""
    raw = raw_config if raw_config is not None else read_config(directory)
    state = load_weights(directory, name, raw)
    check_state_dict(model.state_dict(), state, str(Path(directory) / name))
    model.load_state_dict(state)


def loaded_info(directory: Path, name: str, raw: Mapping[str, Any]) -> dict[str, Any]:
    """What a loaded model records of where it came from (``checkpoint_info``)."""
    return {"path": str(directory), "weights": "ema" if name == EMA_WEIGHTS else "model",
            **{k: raw[k] for k in ("stage", "step") if k in raw}}


def check_state_dict(expected: Mapping[str, torch.Tensor], loaded: Mapping[str, torch.Tensor],
                     source: str) -> None:
    """Raise CheckpointError naming missing / unexpected keys and shape mismatches."""
    missing = sorted(set(expected) - set(loaded))
    unexpected = sorted(set(loaded) - set(expected))
    shapes = [f"{k}: file {tuple(loaded[k].shape)} vs model {tuple(expected[k].shape)}"
              for k in expected if k in loaded and loaded[k].shape != expected[k].shape]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing key(s), e.g. {missing[:3]}")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected key(s), e.g. {unexpected[:3]}")
        if shapes:
            parts.append(f"{len(shapes)} shape mismatch(es), e.g. {'; '.join(shapes[:3])}")
        raise CheckpointError(f"{source} does not match the model: " + "; ".join(parts))


def config_differences(found: Mapping[str, Any], expected: Mapping[str, Any], prefix: str = "") -> list[str]:
    """Human-readable list of fields that differ between two config dicts."""
    out = []
    for key in sorted(set(found) | set(expected)):
        a, b = found.get(key, "<absent>"), expected.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, f"{prefix}{key}.")
        elif _plain(a) != _plain(b):
            out.append(f"{prefix}{key}: checkpoint {a!r} vs expected {b!r}")
    return out


def _plain(v: Any) -> Any:
    return [_plain(x) for x in v] if isinstance(v, list | tuple) else v


def write_checkpoint(directory: Path, *, config: dict[str, Any], model_state: Mapping[str, torch.Tensor],
                     ema_state: Mapping[str, torch.Tensor] | None = None,
                     train_state: dict[str, Any] | None = None) -> Path:
    """Write a complete checkpoint directory atomically; ``config`` gets format and file hashes."""
    directory = Path(directory)
    with atomic_directory(directory) as tmp:
        save_weights(model_state, tmp / MODEL_WEIGHTS)
        if ema_state is not None:
            save_weights(ema_state, tmp / EMA_WEIGHTS)
        if train_state is not None:
            torch.save(train_state, tmp / TRAIN_STATE)
        files = {p.name: file_sha256(p) for p in sorted(tmp.iterdir())}
        (tmp / CONFIG_NAME).write_text(json.dumps({"format": FORMAT, **config, "files": files}, indent=2))
    return directory


def load_train_state(directory: Path) -> dict[str, Any]:
    cfg = read_config(directory)
    path = verify_file(directory, TRAIN_STATE, cfg)
    try:
        # only plain containers, numbers and tensors are stored, so the safe loader suffices
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several unrelated types for a damaged pickle
        raise CheckpointError(f"corrupt checkpoint file {path}: {e}") from None


def periodic_checkpoints(run_dir: Path) -> list[Path]:
    """Complete periodic checkpoints of a run, oldest first (by stage, then step)."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    found = []
    for p in root.iterdir():
        m = _PERIODIC.match(p.name)
        if m and (p / CONFIG_NAME).is_file():
            found.append(((int(m.group(1)), int(m.group(2))), p))
    return [p for _, p in sorted(found)]


def stage_final(run_dir: Path, stage: int) -> Path:
    return Path(run_dir) / f"stage{stage}-final"


def resolve_checkpoint(path: Path) -> Path:
    """A checkpoint directory itself, or a run directory's best one: the Stage-2 final, else the
    Stage-1 final, else its latest periodic checkpoint."""
    path = Path(path)
    if (path / CONFIG_NAME).is_file():
        return path
    for candidate in (stage_final(path, 2), stage_final(path, 1)):
        if (candidate / CONFIG_NAME).is_file():
            return candidate
    periodic = periodic_checkpoints(path)
    if periodic:
        return periodic[-1]
    raise CheckpointError(f"{path} holds no checkpoint (no {CONFIG_NAME}, stage*-final/ or checkpoints/)")


SHIPPED_CHECKPOINT = Path(__file__).resolve().parent.parent / "assets" / "checkpoints" / "topodiff-cpu"
SHIPPED_REGRESSION = SHIPPED_CHECKPOINT.parent / "regress-cpu"  # the regression twin, trained alike


def export_inference(source: Path, out: Path, card: str | None = None) -> Path:
    """An inference-only copy of a checkpoint (or a run's best one): config.json and the EMA weights,
    no live weights or optimizer (a third of the size). ``card`` is written as MODEL_CARD.md.
    ``source``'s provenance (its path, stage, step) is kept in the config under ``exported_from``."""
    src = resolve_checkpoint(Path(source))
    raw = read_config(src)
    weights = verify_file(src, EMA_WEIGHTS, raw)
    out = Path(out)
    with atomic_directory(out) as tmp:
        shutil.copyfile(weights, tmp / EMA_WEIGHTS)
        if card is not None:
            (tmp / "MODEL_CARD.md").write_text(card)
        config = {k: v for k, v in raw.items() if k != "files"}
        config["exported_from"] = {"path": str(src), "files": raw.get("files", {})}
        config["files"] = {EMA_WEIGHTS: file_sha256(tmp / EMA_WEIGHTS)}
        (tmp / CONFIG_NAME).write_text(json.dumps(config, indent=2))
    return out
