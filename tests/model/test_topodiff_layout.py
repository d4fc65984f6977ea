"""Topo-Diff that imagines the layout (ModelConfig.layout): a head beside the denoised fields, or the
layout generated with them; the losses, the decision's read-out and the checkpoint round trip."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dipp.categories import CH_FIRST_CATEGORY, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES
from dipp.config import DiffusionConfig, ModelConfig, StageConfig
from dipp.model import TopoDiff, make_scheduler
from dipp.model.inference import has_layout, predict_fields, predict_layout
from dipp.model.losses import compute_loss, layout_x0
from dipp.model.sampling import sample_layout

from .conftest import TINY, layout_batch

X0 = DiffusionConfig(prediction_type="sample")
STAGE2 = StageConfig(1, 0.5, 0.5, 0.0, False)


def tiny(layout: str, **kw) -> TopoDiff:
    torch.manual_seed(0)
    return TopoDiff(dataclasses.replace(TINY, layout=layout, **kw), X0)


def loss_of(model: TopoDiff, batch, seed: int = 0, weights=(1.0, 1.0)):
    return compute_loss(model, batch, STAGE2, make_scheduler("ddpm", X0), torch.Generator().manual_seed(seed),
                        model.null_goal, top_t_fraction=1.0, layout_weights=weights, model_layout=model.config.layout)


def test_the_layout_adds_output_channels_and_for_generated_input_ones_too():
    head, gen = tiny("head").config, tiny("generated").config
    extra = NUM_ROOM_CLASSES + 6
    assert (head.diffused_channels, head.unet_out_channels) == (2, 2 + extra)
    assert (gen.diffused_channels, gen.unet_out_channels) == (2 + extra, 2 + extra)
    assert gen.unet_in_channels == TINY.unet_in_channels + extra
    assert has_layout(tiny("head")) and not has_layout(tiny("none"))
    with pytest.raises(ValueError, match="layout must be one of"):
        dataclasses.replace(TINY, layout="dense")
    with pytest.raises(ValueError, match="nav_source"):
        dataclasses.replace(TINY, nav_source="all")  # no layout to read
    assert ModelConfig.cpu_layout().layout == "head" and ModelConfig.cpu_layout("generated").map_concat


@pytest.mark.parametrize("layout", ["head", "generated"])
def test_either_way_the_model_learns_the_room_classes(layout):
    model = tiny(layout)
    batch = layout_batch()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for i in range(150):
        out = loss_of(model, batch, i)
        first = first or (out.l_rooms.item(), out.l_nav_all.item())
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    assert out.l_rooms.item() < first[0] / 3 and out.l_nav_all.item() < first[1] / 2
    got = sample_layout(model.eval(), batch["map"], batch["goal"], sampler="ddim", steps=1, guidance=None)
    assert got["rooms"].shape == (8, NUM_ROOM_CLASSES, 16, 16) and got["nav_all"].shape == (8, 6, 16, 16)
    torch.testing.assert_close(got["rooms"].sum(1), torch.ones(8, 16, 16))
    assert (got["rooms"].argmax(1) == batch["rooms"]).float().mean() > 0.8


def test_the_generated_layout_s_losses_skip_what_is_not_known():
    model = tiny("generated")
    batch = layout_batch()
    base = loss_of(model, batch)
    unknown = dict(batch, rooms=batch["rooms"].clone(), nav_all=batch["nav_all"].clone(),
                   nav_known=batch["nav_known"].clone())
    unknown["nav_all"][:, 2] = 1.0
    unknown["nav_known"][:, 2] = False
    masked = dict(batch, nav_known=unknown["nav_known"])
    assert loss_of(model, unknown).l_nav_all.item() == pytest.approx(loss_of(model, masked).l_nav_all.item())
    unknown["rooms"][:, :4] = 255
    assert np.isfinite(loss_of(model, unknown).l_rooms.item())
    assert loss_of(model, unknown).l_rooms.item() != pytest.approx(base.l_rooms.item())
    x0 = layout_x0(unknown, torch.float32)
    assert x0.shape == (8, NUM_ROOM_CLASSES + 6, 16, 16) and bool((x0[:, :NUM_ROOM_CLASSES, :4] == -1).all())
    no_layout = {k: v for k, v in batch.items() if k not in ("rooms", "nav_all", "nav_known")}
    with pytest.raises(ValueError, match="layout targets"):
        loss_of(model, no_layout)


def test_without_a_layout_the_loss_is_the_paper_model_s():
    plain, head = tiny("none"), tiny("head")
    batch = layout_batch()
    a = compute_loss(plain, batch, STAGE2, make_scheduler("ddpm", X0), torch.Generator().manual_seed(0), 6)
    assert a.l_rooms is None and a.pred.shape[1] == 2
    b = loss_of(head, batch)
    assert b.pred.shape[1] == 2 + NUM_ROOM_CLASSES + 6 and b.l_rooms is not None
    # the layout's terms are added to Eq. 5's, which are computed on the fields' channels alone
    torch.testing.assert_close(b.loss - b.l_rooms - b.l_nav_all, 0.5 * b.l_topo + 0.5 * b.l_nav)
    topo, nav = predict_fields(plain.eval(), batch["map"][0], 0, sampler="ddim", steps=1, guidance=None)
    assert topo.shape == nav.shape == (16, 16)


def test_a_decision_reads_the_blend_and_the_goal_s_own_field_where_it_is_on_the_map():
    rates = tuple(tuple(float(v) for v in r) for r in np.linspace(0, 1, 6 * NUM_ROOM_CLASSES).reshape(6, -1))
    model = tiny("head").eval()
    m = torch.rand(2, NUM_MAP_CHANNELS, 16, 16)
    m[0, CH_FIRST_CATEGORY + 1] = 0  # the couch is not on the first map; it is on the second
    goals = torch.tensor([1, 1])
    plain = sample_layout(model, m, goals, sampler="ddim", steps=1, guidance=None)
    model.config = dataclasses.replace(model.config, nav_source="blend", nav_rooms_weight=0.25, goal_room_rates=rates)
    blend = sample_layout(model, m, goals, sampler="ddim", steps=1, guidance=None)
    rooms = torch.einsum("k,khw->hw", torch.tensor(rates[1]), plain["rooms"][0])
    expect = 0.75 * plain["nav_all"][0, 1] + 0.25 * rooms / rooms.max()
    torch.testing.assert_close(blend["fields"][0, 1], expect)
    assert torch.equal(blend["fields"][1], plain["fields"][1])  # on the map: the denoised U_nav
    assert torch.equal(blend["fields"][0, 0], plain["fields"][0, 0])
    one = predict_layout(model, m[0], 1, out_size=32, sampler="ddim", steps=1, guidance=None)
    assert one["rooms"].shape == (NUM_ROOM_CLASSES, 32, 32) and one["nav"].shape == (32, 32)


def test_a_layout_model_round_trips_through_its_checkpoint(tmp_path):
    model = tiny("generated")
    model.save_pretrained(tmp_path / "ck")
    back = TopoDiff.from_pretrained(tmp_path / "ck", weights="model")
    assert back.config == model.config and back.config.layout == "generated"
    m = torch.rand(1, NUM_MAP_CHANNELS, 16, 16)
    a = sample_layout(model.eval(), m, 2, sampler="ddim", steps=2, guidance=2.0, seed=3)
    b = sample_layout(back, m, 2, sampler="ddim", steps=2, guidance=2.0, seed=3)
    for name in ("fields", "rooms", "nav_all"):
        torch.testing.assert_close(a[name], b[name])
