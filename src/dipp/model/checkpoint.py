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
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file
from safetensors.torch import save as save_bytes

from dipp.config import to_dict
from dipp.fileio import file_sha256
from dipp.validation import Fields, InputError, check_config_fields, read_json, show

FORMAT = "dipp-checkpoint/1"
CONFIG_NAME = "config.json"
MODEL_WEIGHTS = "model.safetensors"
EMA_WEIGHTS = "ema.safetensors"
TRAIN_STATE = "train_state.pt"

_PERIODIC = re.compile(r"^stage(\d)-step(\d+)$")


CONFIG_MAX_BYTES = 16 * 2**20
WEIGHTS_CONFIG_KEY = "dipp_model"  # safetensors metadata: the model config the weights were trained with


class CheckpointError(InputError):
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


def save_weights(state_dict: Mapping[str, torch.Tensor], path: Path, model_config: Mapping[str, Any] | None = None
                 ) -> None:
    """Write weights as safetensors; ``model_config`` is stored in the file's metadata, so a config
    edited after training (another input_size, say) is told apart from the weights' own."""
    meta = {"format": "pt"}
    if model_config is not None:
        meta[WEIGHTS_CONFIG_KEY] = json.dumps(dict(model_config), sort_keys=True)
    data = save_bytes({k: v.detach().cpu().contiguous() for k, v in state_dict.items()}, metadata=meta)
    # safetensors writes the metadata in hash-map order, which differs from run to run: sorted, the same
    # weights give the same bytes (a checkpoint's sha256 names it). Written here rather than by save_file,
    # which makes the file 0600: this one gets the mode every other file gets (0666 less the umask).
    n = int.from_bytes(data[:8], "little")
    header = json.loads(data[8:8 + n])
    header["__metadata__"] = dict(sorted(header.get("__metadata__", {}).items()))
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # the tensor data stays 8-byte aligned, as safetensors pads it
    with open(path, "wb") as f:
        f.write(len(text).to_bytes(8, "little") + text)
        f.write(memoryview(data)[8 + n:])


class _ConfigFields(Fields):
    error = CheckpointError


def read_config(directory: Path) -> dict[str, Any]:
    """The checkpoint's config.json, validated (see validate_config)."""
    directory = Path(directory)
    path = directory / CONFIG_NAME
    if not path.is_file():
        raise CheckpointError(f"{directory} is not a checkpoint: no {CONFIG_NAME}")
    try:
        cfg = read_json(path, max_bytes=CONFIG_MAX_BYTES, max_containers=100_000, what="checkpoint config")
    except InputError as e:
        raise CheckpointError(e.source, e.field, f"corrupt checkpoint config: {e.problem}") from None
    validate_config(cfg, str(path))
    return cfg


def validate_config(cfg: Any, source: str) -> None:
    """Refuse a checkpoint config that is not ``dipp-checkpoint/1`` or whose ``model`` and
    ``diffusion`` sections are not valid ModelConfig / DiffusionConfig values (every field of the
    dataclasses, whatever they hold, checked by type and range), or whose file hashes are malformed.
    A regression twin's (``"kind": "regression"``) model section is a RegressorConfig and it has no
    noise schedule."""
    from dipp.config import DiffusionConfig, ModelConfig, RegressorConfig

    p = _ConfigFields(source)
    p.obj(cfg, "<root>")
    p.format(cfg, FORMAT, "dipp-checkpoint")
    kind = p.get(cfg, "kind", default="diffusion")
    if kind not in MODEL_KINDS:
        p.fail("kind", f"must be one of {', '.join(MODEL_KINDS)}, got {show(kind)}")
    if kind == "regression":
        check_config_fields(p, p.get(cfg, "model"), RegressorConfig, "model")
    else:
        check_config_fields(p, p.get(cfg, "model"), ModelConfig, "model")
        check_config_fields(p, p.get(cfg, "diffusion"), DiffusionConfig, "diffusion")
    for key in ("stage", "step", "epoch"):
        if key in cfg:
            p.integer(cfg, key, lo=0)
    files = p.obj(p.get(cfg, "files", default={}), "files")
    for name, digest in files.items():
        if not isinstance(digest, str) or not _SHA256.fullmatch(digest):
            p.fail(f"files.{name}", f"must be a sha256 in hex, got {show(digest)}")


_SHA256 = re.compile(r"[0-9a-f]{64}")
MODEL_KINDS = ("diffusion", "regression")  # config.json's "kind"; absent means diffusion (older checkpoints)


def verify_file(directory: Path, name: str, cfg: Mapping[str, Any]) -> Path:
    """Path of ``name`` in the checkpoint after checking it exists and matches its recorded sha256
    (a file without a recorded sha256 is refused: damage to it could not be seen)."""
    path = Path(directory) / name
    if not path.is_file():
        raise CheckpointError(str(path), "<file>", f"missing: checkpoint {directory} has no {name}")
    files = cfg.get("files")
    expected = files.get(name) if isinstance(files, dict) else None
    if expected is None:
        raise CheckpointError(str(Path(directory) / CONFIG_NAME), f"files.{name}",
                              f"missing: without its sha256 a corrupt {name} would go unnoticed")
    if file_sha256(path) != expected:
        raise CheckpointError(str(path), "<file>", f"corrupt checkpoint file {name}: its sha256 differs from "
                              f"files.{name} in {CONFIG_NAME} (damaged or replaced)")
    return path


def check_weights_file(directory: Path, weights: str = "auto") -> tuple[dict[str, Any], str, dict[str, tuple]]:
    """Everything about a checkpoint's files that can be checked without a model: its config
    (read_config), the weights file's sha256, and the model config recorded in the weights against
    config.json. Returns (config, weights file name, tensor shapes by name); the shapes are held
    against a model by ``dipp.model.inference.check_weights``, which knows both kinds of model."""
    from dipp.config import ModelConfig, RegressorConfig, from_dict

    directory = Path(directory)
    raw = read_config(directory)
    model_cls = RegressorConfig if raw.get("kind") == "regression" else ModelConfig
    name = weights_file(directory, weights)
    path = verify_file(directory, name, raw)
    try:
        with safe_open(str(path), framework="pt") as f:
            shapes = {k: tuple(f.get_slice(k).get_shape()) for k in f.keys()}
            meta = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(str(path), "<file>", f"corrupt checkpoint file {name}: {e}") from None
    source = str(directory / CONFIG_NAME)
    recorded = meta.get(WEIGHTS_CONFIG_KEY)
    if recorded is not None:
        try:
            trained = json.loads(recorded)
        except ValueError:
            raise CheckpointError(f"corrupt checkpoint file {path}: unreadable {WEIGHTS_CONFIG_KEY} metadata") from None
        found = to_dict(from_dict(model_cls, raw["model"]))
        trained = to_dict(from_dict(model_cls, trained)) if isinstance(trained, dict) else {}
        # how a decision reads the outputs (not what the weights compute) may be set after training
        free = getattr(model_cls, "DECISION_FIELDS", ())
        diffs = [k for k in found if k not in free and _plain(found[k]) != _plain(trained.get(k, found[k]))]
        if diffs:
            k = diffs[0]
            raise CheckpointError(source, f"model.{k}", f"{found[k]!r} here, but the weights in {name} were trained "
                                  f"with {trained[k]!r}" + (f" ({len(diffs) - 1} more field(s) differ)"
                                                            if len(diffs) > 1 else ""))
    return raw, name, shapes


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
    return directory, raw, weights_file(directory, weights)


def weights_file(directory: Path, weights: str = "auto") -> str:
    """The weights file a checkpoint is read from: "ema" (what evaluation uses), "model" (live
    weights) or "auto" (EMA when present)."""
    if weights == "auto":
        weights = "ema" if (Path(directory) / EMA_WEIGHTS).is_file() else "model"
    if weights not in ("ema", "model"):
        raise CheckpointError(f"weights must be 'ema', 'model' or 'auto', not {weights!r}")
    return EMA_WEIGHTS if weights == "ema" else MODEL_WEIGHTS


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
    problems = shape_problems({k: tuple(v.shape) for k, v in expected.items()},
                              {k: tuple(v.shape) for k, v in loaded.items()})
    if problems:
        raise CheckpointError(f"{source} does not match the model: " + problems)


def shape_problems(expected: Mapping[str, tuple], loaded: Mapping[str, tuple]) -> str:
    """'' when the tensor names and shapes agree, else what differs (missing, unexpected, shapes)."""
    missing = sorted(set(expected) - set(loaded))
    unexpected = sorted(set(loaded) - set(expected))
    shapes = [f"{k}: file {loaded[k]} vs model {expected[k]}"
              for k in expected if k in loaded and loaded[k] != expected[k]]
    parts = []
    if missing:
        parts.append(f"{len(missing)} missing key(s), e.g. {missing[:3]}")
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected key(s), e.g. {unexpected[:3]}")
    if shapes:
        parts.append(f"{len(shapes)} shape mismatch(es), e.g. {'; '.join(shapes[:3])}")
    return "; ".join(parts)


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
        save_weights(model_state, tmp / MODEL_WEIGHTS, config.get("model"))
        if ema_state is not None:
            save_weights(ema_state, tmp / EMA_WEIGHTS, config.get("model"))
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
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several unrelated types for a damaged pickle
        raise CheckpointError(f"corrupt checkpoint file {path}: {e}") from None
    check_train_state(state, str(path))
    return state


def check_train_state(state: Any, source: str) -> None:
    """Refuse a training state a resume could not use, naming the field: the counters integers
    (>= 0), the optimizer, EMA and random generator states of the kinds training stores."""
    p = _ConfigFields(source)
    p.obj(state, "<root>")
    for key in ("epoch", "batch_in_epoch", "step", "stage_step"):
        p.integer(state, key, lo=0)
    for key in ("steps_per_epoch", "samples_per_step", "processes"):
        if key in state:
            p.integer(state, key, lo=1)
    if "stage" in state:
        p.integer(state, "stage", lo=1, hi=2)
    if "complete" in state:
        p.boolean(state, "complete")
    optimizer = p.obj(p.get(state, "optimizer"), "optimizer")
    p.obj(p.get(optimizer, "state", "optimizer"), "optimizer.state")
    p.array(optimizer, "param_groups", "optimizer", min_len=1)
    ema = p.obj(p.get(state, "ema"), "ema")
    decay = p.number(ema, "decay", "ema", lo=0.0)
    if decay >= 1.0:
        p.fail("ema.decay", f"must be < 1, got {decay:g}")
    p.boolean(ema, "warmup", "ema")
    p.integer(ema, "num_updates", "ema", lo=0)
    rng = p.obj(p.get(state, "rng"), "rng")
    if not isinstance(p.get(rng, "torch", "rng"), torch.Tensor) or rng["torch"].dtype != torch.uint8:
        p.fail("rng.torch", f"must be a uint8 tensor (torch's generator state), got {show(rng['torch'])}")
    if not isinstance(p.get(rng, "python", "rng"), (tuple, list)):
        p.fail("rng.python", f"must be Python's generator state (a tuple), got {show(rng['python'])}")
    p.array(rng, "numpy", "rng", min_len=5, max_len=5)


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


# The defaults are the models that also imagine the layout (room classes, every goal's U_nav): on
# val-v2 their agents lead the ones on topodiff-cpu / regress-cpu (RESULTS.md), which stay shipped
SHIPPED_CHECKPOINT = Path(__file__).resolve().parent.parent / "assets" / "checkpoints" / "topodiff-layout-cpu"
SHIPPED_REGRESSION = SHIPPED_CHECKPOINT.parent / "regress-layout-cpu"  # the regression twin, trained alike


def export_inference(source: Path, out: Path, card: str | None = None,
                     model: Callable[[dict[str, Any]], dict[str, Any]] | None = None) -> Path:
    """An inference-only copy of a checkpoint (or a run's best one): config.json and the EMA weights,
    no live weights or optimizer (a third of the size). ``card`` is written as MODEL_CARD.md; ``model``,
    given the config's ``model`` section, returns the one the export is to have (the same network: e.g.
    how a decision reads its outputs). ``source``'s provenance (its path, stage, step) is kept in the
    config under ``exported_from``."""
    src = resolve_checkpoint(Path(source))
    raw = read_config(src)
    weights = verify_file(src, EMA_WEIGHTS, raw)
    out = Path(out)
    with atomic_directory(out) as tmp:
        shutil.copyfile(weights, tmp / EMA_WEIGHTS)
        if card is not None:
            (tmp / "MODEL_CARD.md").write_text(card)
        config = {k: v for k, v in raw.items() if k != "files"}
        if model is not None:
            config["model"] = model(config["model"])
        config["exported_from"] = {"path": str(src), "files": raw.get("files", {})}
        config["files"] = {EMA_WEIGHTS: file_sha256(tmp / EMA_WEIGHTS)}
        (tmp / CONFIG_NAME).write_text(json.dumps(config, indent=2))
    return out
