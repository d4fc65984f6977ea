from __future__ import annotations

import dataclasses
import json
import os
import stat

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

from dipp.model import EMA, CheckpointError, SyntheticPairs, TopoDiff, sample
from dipp.model.checkpoint import atomic_directory, resolve_checkpoint, save_weights, write_checkpoint

from .conftest import TINY


def _maps():
    d = SyntheticPairs(2, 16, seed=5)
    return torch.stack([d[i]["map"] for i in range(2)]), [int(d[i]["goal"]) for i in range(2)]


def test_save_and_load_give_identical_samples(tiny_model, tmp_path):
    maps, goals = _maps()
    before = sample(tiny_model, maps, goals, sampler="ddpm", steps=5, seed=11)
    tiny_model.save_pretrained(tmp_path / "m")
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["config.json", "model.safetensors"]
    loaded = TopoDiff.from_pretrained(tmp_path / "m")
    assert loaded.config == TINY and loaded.checkpoint_info["weights"] == "model"
    after = sample(loaded, maps, goals, sampler="ddpm", steps=5, seed=11)
    assert torch.equal(before[0], after[0]) and torch.equal(before[1], after[1])


def test_checkpoint_prefers_ema_weights(tiny_model, tmp_path):
    ema_state = {k: torch.zeros_like(v) if v.is_floating_point() else v for k, v in tiny_model.state_dict().items()}
    write_checkpoint(tmp_path / "run" / "stage2-final", config=tiny_model.config_dict(),
                     model_state=tiny_model.state_dict(), ema_state=ema_state)
    # a run directory resolves to its best checkpoint; evaluation gets the EMA weights
    m = TopoDiff.from_pretrained(tmp_path / "run")
    assert m.checkpoint_info["weights"] == "ema"
    assert all(not p.detach().any() for p in m.parameters())
    live = TopoDiff.from_pretrained(tmp_path / "run", weights="model")
    assert torch.equal(live.unet.conv_in.weight, tiny_model.unet.conv_in.weight)
    assert resolve_checkpoint(tmp_path / "run") == tmp_path / "run" / "stage2-final"


def test_other_config_is_refused_by_name(tiny_model, tmp_path):
    tiny_model.save_pretrained(tmp_path / "m")
    other = dataclasses.replace(TINY, block_out_channels=(16, 16), cross_attention_dim=8)
    with pytest.raises(CheckpointError, match="block_out_channels") as e:
        TopoDiff.from_pretrained(tmp_path / "m", config=other)
    assert "cross_attention_dim" in str(e.value)
    # a config.json that no longer matches its weights: the shape mismatch is named
    cfg_path = tmp_path / "m" / "config.json"
    raw = json.loads(cfg_path.read_text())
    raw["model"]["cross_attention_dim"] = 8
    cfg_path.write_text(json.dumps(raw))
    named = r"shape mismatch.*context_mlp.2.weight: file \(32, 32\) vs model \(16, 32\)"
    with pytest.raises(CheckpointError, match=named):
        TopoDiff.from_pretrained(tmp_path / "m")


def test_corrupt_files_are_refused(tiny_model, tmp_path):
    tiny_model.save_pretrained(tmp_path / "m")
    w = tmp_path / "m" / "model.safetensors"
    data = bytearray(w.read_bytes())
    data[-10] ^= 0xFF  # same size, one byte flipped: caught by the sha256 in config.json
    w.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="corrupt.*model.safetensors.*sha256"):
        TopoDiff.from_pretrained(tmp_path / "m")
    # truncated and without a recorded hash: safetensors' own check, same error type
    cfg_path = tmp_path / "m" / "config.json"
    raw = json.loads(cfg_path.read_text())
    del raw["files"]
    cfg_path.write_text(json.dumps(raw))
    w.write_bytes(bytes(data[:100]))
    with pytest.raises(CheckpointError, match="corrupt.*model.safetensors"):
        TopoDiff.from_pretrained(tmp_path / "m")
    cfg_path.write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt checkpoint config"):
        TopoDiff.from_pretrained(tmp_path / "m")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        TopoDiff.from_pretrained(tmp_path / "nothing")


def test_atomic_directory_never_leaves_half_a_checkpoint(tmp_path):
    final = tmp_path / "ck"
    with pytest.raises(RuntimeError):
        with atomic_directory(final) as tmp:
            (tmp / "a").write_text("partial")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []
    with atomic_directory(final) as tmp:
        (tmp / "a").write_text("one")
    with atomic_directory(final) as tmp:
        (tmp / "a").write_text("two")
    assert (final / "a").read_text() == "two" and [p.name for p in tmp_path.iterdir()] == ["ck"]


def test_weight_files_are_the_same_bytes_for_the_same_weights_and_follow_the_umask(tiny_model, tmp_path):
    state = tiny_model.state_dict()
    old = os.umask(0o007)
    try:
        for k in range(8):  # safetensors' own metadata order changes from one write to the next
            save_weights(state, tmp_path / f"w{k}.safetensors", tiny_model.config_dict()["model"])
    finally:
        os.umask(old)
    files = sorted(tmp_path.iterdir())
    assert len({f.read_bytes() for f in files}) == 1
    assert {stat.S_IMODE(f.stat().st_mode) for f in files} == {0o660}
    loaded = load_file(str(files[0]))
    assert loaded.keys() == state.keys() and all(torch.equal(loaded[k], state[k]) for k in state)
    data = files[0].read_bytes()
    header = json.loads(data[8:8 + int.from_bytes(data[:8], "little")])
    assert list(header["__metadata__"]) == ["dipp_model", "format"]  # sorted
    with safe_open(str(files[0]), framework="pt") as f:
        assert json.loads(f.metadata()["dipp_model"])["input_size"] == 16


def test_ema_average_and_swap(tiny_model):
    ema = EMA(tiny_model, decay=0.5, warmup=False)
    w0 = tiny_model.unet.conv_in.weight.detach().clone()
    with torch.no_grad():
        tiny_model.unet.conv_in.weight.add_(1.0)
    ema.update(tiny_model)
    key = "unet.conv_in.weight"
    torch.testing.assert_close(ema.shadow[key], w0 + 0.5)
    with ema.applied(tiny_model):
        torch.testing.assert_close(tiny_model.unet.conv_in.weight, w0 + 0.5)
    torch.testing.assert_close(tiny_model.unet.conv_in.weight, w0 + 1.0)
    warm = EMA(tiny_model, decay=0.9999)
    assert warm.current_decay() == pytest.approx(0.1)  # (1 + 0) / (10 + 0)


def test_export_keeps_only_the_ema_weights_and_samples_the_same(tiny_model, tmp_path):
    from dipp.model.checkpoint import export_inference, read_config

    ema_state = {k: v + 0.01 if v.is_floating_point() else v for k, v in tiny_model.state_dict().items()}
    write_checkpoint(tmp_path / "run" / "stage2-final", config={**tiny_model.config_dict(), "stage": 2, "step": 7},
                     model_state=tiny_model.state_dict(), ema_state=ema_state, train_state={"step": 7})
    out = export_inference(tmp_path / "run", tmp_path / "shipped", card="# card\n")
    assert sorted(p.name for p in out.iterdir()) == ["MODEL_CARD.md", "config.json", "ema.safetensors"]
    raw = read_config(out)
    assert raw["step"] == 7 and raw["exported_from"]["path"].endswith("stage2-final")
    maps, goals = _maps()
    a = sample(TopoDiff.from_pretrained(tmp_path / "run"), maps, goals, sampler="ddim", steps=3, seed=2)
    b = sample(TopoDiff.from_pretrained(out), maps, goals, sampler="ddim", steps=3, seed=2)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    (out / "ema.safetensors").write_bytes(b"damaged")
    with pytest.raises(CheckpointError, match="sha256 differs"):
        TopoDiff.from_pretrained(out)
