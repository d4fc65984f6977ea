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
    paper_layout = ModelConfig.cpu_paper()
    assert paper_layout.map_channels == NUM_MAP_CHANNELS and paper_layout.input_size == 32
    assert not paper_layout.map_concat and not paper_layout.goal_planes  # the paper's conditioning only
    unet_params = sum(p.numel() for p in TopoDiff(paper_layout).unet.parameters())
    assert 1.0e6 < unet_params < 2.0e6  # DESIGN.md's measured layout: ~1.4 M
    recipe = ModelConfig.cpu()
    assert recipe.input_size == 48 and recipe.map_concat and recipe.goal_planes
    assert TopoDiff(recipe).unet.config.in_channels == 2 + NUM_MAP_CHANNELS + NUM_GOALS
    assert DiffusionConfig().prediction_type == "epsilon" and DiffusionConfig.cpu().prediction_type == "sample"
    assert DiffusionConfig().guidance_scale == 7.5 and DiffusionConfig().decision_sampler == "dpm++"  # the paper's w
    cpu = DiffusionConfig.cpu()
    assert (cpu.decision_sampler, cpu.fast_steps, cpu.guidance_scale) == ("ddim", 1, 1.0)
    with pytest.raises(ValueError, match="divisible"):
        ModelConfig(input_size=100)
    with pytest.raises(ValueError, match="prediction_type"):
        DiffusionConfig(prediction_type="x0")


def test_goal_planes_carry_the_goal_and_the_null_branch_gets_none():
    import dataclasses

    from dipp.model.base import goal_planes

    planes = goal_planes(torch.tensor([2, NUM_GOALS]), NUM_GOALS, (4, 4))
    assert planes.shape == (2, NUM_GOALS, 4, 4)
    assert planes[0, 2].eq(1).all() and planes[0].sum() == 16 and planes[1].sum() == 0  # null: all zero
    cfg = dataclasses.replace(TINY, goal_planes=True)
    torch.manual_seed(0)
    model = TopoDiff(cfg).eval()
    assert model.unet.config.in_channels == cfg.field_channels + NUM_GOALS
    x, t, m = torch.randn(2, 2, 16, 16), torch.tensor([10, 10]), torch.rand(2, NUM_MAP_CHANNELS, 16, 16)
    with torch.no_grad():
        a, b = model(x, t, m, torch.tensor([0, 0])), model(x, t, m, torch.tensor([3, 3]))
        # guidance 1 is the conditional branch, 0 the null branch: each with its own goal planes
        g = model.goal_tensor(3, 2)
        null = torch.full_like(g, model.null_goal)
        ctx = torch.cat([model.context(model.encode_map(m), g), model.context(model.encode_map(m), null)])
        spatial = torch.cat([model.spatial(m, g), model.spatial(m, null)])
        torch.testing.assert_close(guided_eps(model, x, t[:1], ctx, 1.0, spatial), b)
        torch.testing.assert_close(guided_eps(model, x, t[:1], ctx, 0.0, spatial), model(x, t, m, null))
    assert not torch.allclose(a, b)


def _count_batches(model, monkeypatch) -> list[int]:
    """The batch size of every UNet call the model makes from now on."""
    batches: list[int] = []
    real = model.denoise

    def spy(x_t, t, context, spatial=None):
        batches.append(x_t.shape[0])
        return real(x_t, t, context, spatial)

    monkeypatch.setattr(model, "denoise", spy)
    return batches


def test_several_samples_per_decision_are_one_batched_call_and_their_mean(tiny_model, monkeypatch):
    m = torch.rand(NUM_MAP_CHANNELS, 16, 16)
    one = sample(tiny_model, m, 1, sampler="ddim", steps=2, seed=5)
    again = sample(tiny_model, m, 1, sampler="ddim", steps=2, seed=5, samples=1)
    assert torch.equal(one[0], again[0])
    batches = _count_batches(tiny_model, monkeypatch)
    four = sample(tiny_model, m, 1, sampler="ddim", steps=2, seed=5, samples=4)
    assert batches == [8, 8]  # 4 samples x (cond + null), in one forward per step
    assert four[0].shape == one[0].shape and not torch.equal(four[0], one[0])
    with pytest.raises(ValueError, match="samples"):
        sample(tiny_model, m, 1, sampler="ddim", steps=2, samples=0)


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


@pytest.mark.parametrize("prediction", ["epsilon", "sample", "v_prediction"])
@pytest.mark.parametrize("sampler", ["ddpm", "ddim", "dpm++"])
def test_samplers_recover_x0_from_a_slightly_wrong_predictor(monkeypatch, sampler, prediction):
    """Given the true noise (x0, v) of a known field plus a small error, every sampler lands on the field."""
    torch.manual_seed(0)
    tiny_model = TopoDiff(TINY, DiffusionConfig(prediction_type=prediction)).eval()
    size = tiny_model.config.input_size
    yy, xx = np.mgrid[0:size, 0:size] / size
    u0 = torch.tensor(np.stack([np.exp(-((yy - 0.5) ** 2 + (xx - 0.3) ** 2) / 0.02), xx]), dtype=torch.float32)
    x0 = 2 * u0 - 1
    abar = make_scheduler("ddpm", DiffusionConfig()).alphas_cumprod
    gen = torch.Generator().manual_seed(0)

    def oracle(x_t, t, context, spatial=None):
        a = abar[int(t[0])]
        eps = (x_t - a.sqrt() * x0) / (1 - a).sqrt()
        out = {"epsilon": eps, "sample": x0, "v_prediction": a.sqrt() * eps - (1 - a).sqrt() * x0}[prediction]
        return out + 0.1 * torch.randn(eps.shape, generator=gen)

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


def test_guidance_one_is_the_conditional_branch_at_half_the_cost(tiny_model, monkeypatch):
    m = torch.rand(NUM_MAP_CHANNELS, 16, 16)
    alone = sample(tiny_model, m, 2, sampler="ddim", steps=2, guidance=None, seed=3)
    batches = _count_batches(tiny_model, monkeypatch)
    one = sample(tiny_model, m, 2, sampler="ddim", steps=2, guidance=1.0, seed=3)
    assert batches == [1, 1] and torch.equal(one[0], alone[0]) and torch.equal(one[1], alone[1])
