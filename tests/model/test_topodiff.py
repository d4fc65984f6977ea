from __future__ import annotations

import numpy as np
import pytest
import torch

from dipp.categories import NUM_GOALS, NUM_MAP_CHANNELS
from dipp.config import DiffusionConfig, ModelConfig
from dipp.model import ResNet18Encoder, SyntheticPairs, TopoDiff, make_scheduler, sample
from dipp.model.sampling import guided_eps

from .conftest import TINY


@pytest.mark.parametrize("norm", ["batch", "group"])
def test_encoder_gives_a_feature_vector(norm):
    enc = ResNet18Encoder(NUM_MAP_CHANNELS, (8, 16, 16, 32), out_dim=24, pool=2, norm=norm).eval()
    assert enc(torch.rand(3, NUM_MAP_CHANNELS, 64, 64)).shape == (3, 24)
    # a ResNet-18: stem + 4 stages of 2 BasicBlocks
    assert sum(len(s) for s in enc.stages) == 8


def test_forward_shapes_and_goal_handling(tiny_model):
    x, t = torch.randn(3, 2, 16, 16), torch.tensor([0, 500, 999])
    m = torch.rand(3, NUM_MAP_CHANNELS, 16, 16)
    eps = tiny_model(x, t, m, torch.tensor([0, 5, NUM_GOALS]))
    assert eps.shape == (3, 2, 16, 16)
    assert tiny_model.null_goal == NUM_GOALS == 6
    assert tiny_model.goal_tensor(None, 2).tolist() == [6, 6]
    assert tiny_model.goal_tensor(-1, 2).tolist() == [6, 6]
    assert tiny_model.goal_tensor([1, -1], 2).tolist() == [1, 6]
    with pytest.raises(ValueError, match="out of range"):
        tiny_model.goal_tensor(7, 1)
    with pytest.raises(ValueError, match="map must be"):
        tiny_model(x, t, torch.rand(3, 4, 16, 16), None)
    ctx = tiny_model.context(tiny_model.encode_map(m), tiny_model.goal_tensor(0, 3))
    assert ctx.shape == (3, TINY.context_tokens, TINY.cross_attention_dim)


def test_presets_build():
    cfg = ModelConfig.cpu()
    assert cfg.map_channels == NUM_MAP_CHANNELS and cfg.input_size == 32
    unet_params = sum(p.numel() for p in TopoDiff(cfg).unet.parameters())
    assert 1.0e6 < unet_params < 2.0e6  # DESIGN.md's measured layout: ~1.4 M
    with pytest.raises(ValueError, match="divisible"):
        ModelConfig(input_size=100)


def test_schedulers_use_the_paper_schedule():
    for name in ("ddpm", "ddim", "dpm++"):
        s = make_scheduler(name, DiffusionConfig())
        assert s.config.num_train_timesteps == 1000 and s.config.beta_schedule == "linear"
        assert s.config.beta_start == 1e-4 and s.config.beta_end == 0.02
    dpm = make_scheduler("dpm++", DiffusionConfig())
    assert dpm.config.algorithm_type == "dpmsolver++"
    # x0 clipped to the fields' [-1, 1] like DDPM / DDIM's clip_sample: unclipped, a trained cpu model's
    # 20-step samples came out as noise (mean |row-to-row step| 0.49 against the targets' 0.04)
    assert dpm.config.thresholding and dpm.config.sample_max_value == 1.0
    with pytest.raises(ValueError, match="unknown sampler"):
        make_scheduler("euler", DiffusionConfig())


def _pairs(n=2):
    d = SyntheticPairs(n, 16, seed=3)
    return torch.stack([d[i]["map"] for i in range(n)]), [int(d[i]["goal"]) for i in range(n)]


def test_cfg_at_guidance_one_is_the_conditional_branch(tiny_model):
    maps, goals = _pairs()
    for sampler in ("ddim", "dpm++", "ddpm"):
        cond = sample(tiny_model, maps, goals, sampler=sampler, steps=4, guidance=None, seed=1)
        cfg1 = sample(tiny_model, maps, goals, sampler=sampler, steps=4, guidance=1.0, seed=1)
        for a, b in zip(cond, cfg1, strict=True):
            torch.testing.assert_close(a, b, atol=1e-4, rtol=0)
    # the combination itself: w = 1 -> cond, w = 0 -> null, from one forward of batch 2B
    m = maps.float()
    feat = tiny_model.encode_map(m)
    g = tiny_model.goal_tensor(goals, 2)
    c_cond, c_null = tiny_model.context(feat, g), tiny_model.context(feat, torch.full_like(g, 6))
    x, t = torch.randn(2, 2, 16, 16), torch.tensor([400])
    with torch.no_grad():
        both = torch.cat([c_cond, c_null])
        torch.testing.assert_close(guided_eps(tiny_model, x, t, both, 1.0), tiny_model.denoise(x, t.expand(2), c_cond),
                                   atol=1e-5, rtol=0)
        torch.testing.assert_close(guided_eps(tiny_model, x, t, both, 0.0), tiny_model.denoise(x, t.expand(2), c_null),
                                   atol=1e-5, rtol=0)


def test_cfg_runs_one_batched_forward_per_step(tiny_model):
    maps, goals = _pairs(3)
    batches = []
    hook = tiny_model.unet.register_forward_hook(lambda mod, args, out: batches.append(args[0].shape[0]))
    sample(tiny_model, maps, goals, sampler="dpm++", steps=5, guidance=7.5, seed=0)
    hook.remove()
    assert batches == [6] * 5


def test_sampling_is_seeded_and_batched(tiny_model):
    maps, goals = _pairs()
    a = sample(tiny_model, maps, goals, steps=3, seed=7)
    b = sample(tiny_model, maps, goals, steps=3, seed=7)
    c = sample(tiny_model, maps, goals, steps=3, seed=8)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])
    assert not torch.equal(a[0], c[0])
    assert a[0].shape == a[1].shape == (2, 16, 16)
    assert 0.0 <= float(a[0].min()) and float(a[0].max()) <= 1.0
    # one numpy map -> numpy (H, W) fields; maps at another resolution are resized in and out
    big = torch.nn.functional.interpolate(maps[:1], size=32)[0].numpy()
    topo, nav = sample(tiny_model, big, goals[0], sampler="ddpm", steps=3, seed=7, out_size=32)
    assert isinstance(topo, np.ndarray) and topo.shape == nav.shape == (32, 32)
    # item i's starting noise is its own: a batch-mate does not change it (up to float noise)
    single = sample(tiny_model, maps[:1], goals[:1], sampler="dpm++", steps=3, seed=7)
    torch.testing.assert_close(single[0][0], a[0][0], atol=1e-3, rtol=0)


def test_sample_restores_training_mode(tiny_model):
    maps, goals = _pairs(1)
    tiny_model.train()
    sample(tiny_model, maps, goals, steps=2)
    assert tiny_model.training


@pytest.mark.parametrize("sampler", ["ddpm", "ddim", "dpm++"])
def test_samplers_recover_x0_from_a_slightly_wrong_noise_predictor(tiny_model, monkeypatch, sampler):
    """Given the true noise of a known field plus a small error, every sampler lands on the field."""
    size = tiny_model.config.input_size
    yy, xx = np.mgrid[0:size, 0:size] / size
    u0 = torch.tensor(np.stack([np.exp(-((yy - 0.5) ** 2 + (xx - 0.3) ** 2) / 0.02), xx]), dtype=torch.float32)
    x0 = 2 * u0 - 1
    abar = make_scheduler("ddpm", DiffusionConfig()).alphas_cumprod
    gen = torch.Generator().manual_seed(0)

    def oracle(x_t, t, context, spatial=None):
        a = abar[int(t[0])]
        eps = (x_t - a.sqrt() * x0) / (1 - a).sqrt()
        return eps + 0.1 * torch.randn(eps.shape, generator=gen)

    monkeypatch.setattr(tiny_model, "denoise", oracle)
    m = torch.rand(tiny_model.config.map_channels, size, size)
    topo, nav = sample(tiny_model, m, None, sampler=sampler, steps=100 if sampler == "ddpm" else 20, guidance=None,
                       seed=1)
    err = (torch.stack([torch.as_tensor(topo), torch.as_tensor(nav)]) - u0).abs().mean()
    assert err < 0.08, f"{sampler}: mean abs error {err:.3f}"


def test_map_concat_stacks_the_map_onto_the_unet_input(tmp_path):
    import dataclasses

    cfg = dataclasses.replace(TINY, map_concat=True)
    model = TopoDiff(cfg).eval()
    assert model.unet.config.in_channels == cfg.field_channels + cfg.map_channels
    size, b = cfg.input_size, 2
    x, t = torch.randn(b, 2, size, size), torch.tensor([10, 500])
    maps = torch.rand(b, cfg.map_channels, size, size)
    with torch.no_grad():
        eps = model(x, t, maps, torch.tensor([0, 1]))
        other = model(x, t, maps.flip(-1), torch.tensor([0, 1]))
    assert eps.shape == x.shape and not torch.allclose(eps, other)  # the map's layout reaches the UNet
    with pytest.raises(ValueError, match="spatial"):
        model.denoise(x, t, torch.zeros(b, cfg.context_tokens, cfg.cross_attention_dim))
    model.save_pretrained(tmp_path / "m")
    loaded = TopoDiff.from_pretrained(tmp_path / "m")
    a = sample(model, maps[0], 1, sampler="dpm++", steps=3, seed=4)
    c = sample(loaded, maps[0], 1, sampler="dpm++", steps=3, seed=4)
    assert loaded.config.map_concat and torch.equal(a[0], c[0]) and torch.equal(a[1], c[1])
