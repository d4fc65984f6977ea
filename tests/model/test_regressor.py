"""The regression twin: same inputs and outputs as Topo-Diff, one forward pass, its own checkpoints."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from dipp.categories import NUM_MAP_CHANNELS, category_channel
from dipp.config import RegressorConfig, StageConfig
from dipp.model import CheckpointError, SyntheticPairs, TopoDiff
from dipp.model.checkpoint import read_config
from dipp.model.inference import load_model, model_kind, predict_fields
from dipp.model.losses import regression_loss
from dipp.model.regressor import PotentialRegressor, goal_marks
from dipp.train import PairCollator, train_command

from .conftest import TINY, layout_batch

SMALL = RegressorConfig(input_size=16, widths=(8, 16, 16), norm_num_groups=4)


def test_fields_are_in_unit_range_and_depend_on_map_and_goal():
    torch.manual_seed(0)
    model = PotentialRegressor(SMALL).eval()
    m = torch.rand(2, NUM_MAP_CHANNELS, 16, 16)
    with torch.no_grad():
        u = model(m, torch.tensor([0, 0]))
        other_goal = model(m, torch.tensor([4, 4]))
        null = model(m, None)
    assert u.shape == (2, 2, 16, 16) and float(u.min()) >= 0 and float(u.max()) <= 1
    assert not torch.allclose(u, other_goal) and not torch.allclose(u, null)
    # any map size goes through the same resize as Topo-Diff's
    topo, nav = predict_fields(model, np.random.rand(NUM_MAP_CHANNELS, 40, 40).astype(np.float32), 2, out_size=40)
    assert topo.shape == (40, 40) and isinstance(nav, np.ndarray)
    with pytest.raises(ValueError, match="divisible"):
        RegressorConfig(input_size=18, widths=(8, 16, 16), norm_num_groups=4)


def test_checkpoints_say_their_kind_and_load_through_one_door(tmp_path):
    torch.manual_seed(0)
    model = PotentialRegressor(SMALL)
    model.save_pretrained(tmp_path / "reg")
    assert read_config(tmp_path / "reg")["kind"] == "regression"
    loaded = load_model(tmp_path / "reg")
    assert isinstance(loaded, PotentialRegressor) and model_kind(loaded) == "regression"
    m = torch.rand(NUM_MAP_CHANNELS, 16, 16)
    a, b = predict_fields(model, m, 1), predict_fields(loaded, m, 1, sampler="ddim", steps=3, seed=9)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])  # deterministic: sampler settings ignored
    TopoDiff(TINY).save_pretrained(tmp_path / "diff")
    assert isinstance(load_model(tmp_path / "diff"), TopoDiff)
    with pytest.raises(CheckpointError, match="regression"):
        TopoDiff.from_pretrained(tmp_path / "reg")
    with pytest.raises(CheckpointError, match="diffusion"):
        PotentialRegressor.from_pretrained(tmp_path / "diff")


def test_regression_loss_masks_stage1_nav_and_trains():
    torch.manual_seed(0)
    model = PotentialRegressor(SMALL)
    d = SyntheticPairs(8, 16, 0)
    batch = PairCollator(16, NUM_MAP_CHANNELS)([d[i] for i in range(8)])
    stage1 = StageConfig(1, 1.0, 0.0, 1.0, True)
    out = regression_loss(model, batch, stage1, torch.Generator().manual_seed(0), model.null_goal)
    assert out.goal.tolist() == [6] * 8 and torch.all(out.target[:, 1] == 0)
    assert out.loss.item() == pytest.approx(out.l_topo.item())
    stage2 = StageConfig(1, 0.5, 0.5, 0.0, False)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for i in range(60):
        out = regression_loss(model, batch, stage2, torch.Generator().manual_seed(i), model.null_goal)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        losses.append(out.loss.item())
    assert losses[-1] < losses[0] / 3, (losses[0], losses[-1])


def test_dipp_train_trains_the_twin_with_the_curriculum_and_resumes(tmp_path):
    from dipp.model.presets import apply_overrides, preset_configs

    model_cfg, _, _ = preset_configs("regress-cpu")
    assert isinstance(model_cfg, RegressorConfig) and model_cfg.input_size == 48
    small = [f"model.{f.name}={v}" for f, v in ((dataclasses.fields(SMALL)[0], 16),)] + [
        "model.widths=[8, 16, 16]", "model.norm_num_groups=4"]
    assert apply_overrides({"model": model_cfg}, small)["model"] == SMALL
    run = tmp_path / "run"
    r = train_command("synthetic:8", str(run), preset="regress-cpu", batch_size=4, max_steps=2, progress=False,
                      settings=small)
    assert not r.completed and read_config(r.checkpoint)["kind"] == "regression"
    with pytest.raises(FileExistsError):
        train_command("synthetic:8", str(run), preset="regress-cpu", batch_size=4, max_steps=1, progress=False,
                      settings=small)
    r2 = train_command("synthetic:8", str(run), preset="regress-cpu", batch_size=4, max_steps=1, progress=False,
                       settings=small, resume=True)
    assert r2.step == 3 and isinstance(load_model(run), PotentialRegressor)
    with pytest.raises(CheckpointError, match="regression"):  # a diffusion run cannot resume from it
        train_command("synthetic:8", str(run), preset="cpu-paper", batch_size=4, max_steps=1, progress=False,
                      resume=True)


def test_regression_checkpoints_are_validated_by_their_own_config(tmp_path):
    import json

    from dipp.model.inference import check_weights

    torch.manual_seed(0)
    PotentialRegressor(SMALL).save_pretrained(tmp_path / "reg")
    raw = check_weights(tmp_path / "reg")  # no noise schedule needed; shapes checked against the twin
    assert raw["kind"] == "regression" and "diffusion" not in raw
    path = tmp_path / "reg" / "config.json"
    cfg = json.loads(path.read_text())
    for edit, field in ((lambda c: c.update(kind="gan"), "kind"),
                        (lambda c: c["model"].update(widths="wide"), "model.widths")):
        bad = json.loads(json.dumps(cfg))
        edit(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(CheckpointError, match=field):
            check_weights(tmp_path / "reg")


def test_an_edited_input_size_on_the_shipped_checkpoint_is_caught(tmp_path):
    """The shipped weights record the model config they were trained with, so an edit of a field that
    changes no tensor shape (input_size) is refused too."""
    import json
    import shutil

    from dipp.model.checkpoint import SHIPPED_CHECKPOINT
    from dipp.model.inference import check_weights

    copy = tmp_path / "shipped"
    shutil.copytree(SHIPPED_CHECKPOINT, copy)
    cfg = json.loads((copy / "config.json").read_text())
    assert check_weights(copy)["model"]["input_size"] == cfg["model"]["input_size"] == 48
    cfg["model"]["input_size"] = 64
    (copy / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="model.input_size"):
        check_weights(copy)


LAYOUT = dataclasses.replace(SMALL, layout_head=True)


def test_the_layout_heads_learn_room_classes_and_every_goal_s_field():
    torch.manual_seed(0)
    model = PotentialRegressor(LAYOUT)
    batch = layout_batch()
    stage2 = StageConfig(1, 0.5, 0.5, 0.0, False)
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    first = None
    for i in range(80):
        out = regression_loss(model, batch, stage2, torch.Generator().manual_seed(i), model.null_goal,
                              layout_weights=(1.0, 1.0))
        first = first or (out.l_rooms.item(), out.l_nav_all.item())
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    assert out.l_rooms.item() < first[0] / 4 and out.l_nav_all.item() < first[1] / 3
    pred = model.predict_layout(batch["map"], batch["goal"])
    assert pred["rooms"].shape == (8, 8, 16, 16) and torch.allclose(pred["rooms"].sum(1), torch.ones(8, 16, 16))
    assert (pred["rooms"].argmax(1) == batch["rooms"]).float().mean() > 0.9
    assert pred["nav_all"].shape == (8, 6, 16, 16) and torch.equal(pred["fields"], model.predict(batch["map"],
                                                                                               batch["goal"]))


def test_the_layout_losses_skip_what_is_not_known():
    torch.manual_seed(0)
    model = PotentialRegressor(LAYOUT)
    batch = layout_batch()
    stage2 = StageConfig(1, 0.5, 0.5, 0.0, False)

    def losses(b):
        out = regression_loss(model, b, stage2, torch.Generator().manual_seed(0), model.null_goal,
                              layout_weights=(0.1, 0.5))
        return out.l_rooms.item(), out.l_nav_all.item()

    base = losses(batch)
    # unknown rooms (255) and fields marked unknown do not count, whatever they hold
    unknown = dict(batch, rooms=batch["rooms"].clone(), nav_all=batch["nav_all"].clone(),
                   nav_known=batch["nav_known"].clone())
    unknown["rooms"][:, :4] = 255
    unknown["nav_all"][:, 2] = 1.0
    unknown["nav_known"][:, 2] = False
    masked = dict(batch, nav_known=unknown["nav_known"])
    assert losses(unknown)[1] == pytest.approx(losses(masked)[1])
    assert losses(unknown)[0] != pytest.approx(base[0]) and np.isfinite(losses(unknown)[0])
    no_layout = {k: v for k, v in batch.items() if k not in ("rooms", "nav_all", "nav_known")}
    with pytest.raises(ValueError, match="layout targets"):
        losses(no_layout)
    with pytest.raises(ValueError, match="no layout heads"):
        PotentialRegressor(SMALL)(batch["map"], batch["goal"], layout=True)


def test_layout_heads_on_levels_of_their_own_leave_the_field_head_alone():
    torch.manual_seed(0)
    own = dataclasses.replace(LAYOUT, layout_own_levels=1)
    model = PotentialRegressor(own).eval()
    batch = layout_batch()
    shared = PotentialRegressor(LAYOUT)
    # the field head's path has the shared model's weights and names; the copy is all that is added
    assert set(model.state_dict()) - set(shared.state_dict()) == {k for k in model.state_dict()
                                                                  if k.startswith("layout_up.")}
    before = model(batch["map"], batch["goal"], layout=True)
    with torch.no_grad():
        for p in model.layout_up.parameters():
            p.add_(torch.randn_like(p))
    after = model(batch["map"], batch["goal"], layout=True)
    assert torch.equal(before["fields"], after["fields"])
    assert not torch.allclose(before["room_logits"], after["room_logits"])
    assert not torch.allclose(before["nav_all"], after["nav_all"])
    # the layout losses' gradient reaches the copy and the shared levels, never the field head
    out = regression_loss(model.train(), batch, StageConfig(1, 0.5, 0.5, 0.0, False), torch.Generator().manual_seed(0),
                          model.null_goal, layout_weights=(1.0, 1.0))
    (out.l_rooms + out.l_nav_all).backward()
    assert model.head.weight.grad is None and model.up[-1][0].weight.grad is None
    assert model.layout_up[0][0].weight.grad is not None and model.down[0][0].weight.grad is not None
    for bad in (dict(layout_own_levels=3), dict(layout_own_levels=-1), dict(layout_own_levels=1, layout_head=False),
                dict(rooms_train_shared=False)):
        with pytest.raises(ValueError, match="layout_own_levels"):
            dataclasses.replace(LAYOUT, **bad)
    # with the shared levels kept out of it, the room classes' loss trains the layout's own levels only
    apart = PotentialRegressor(dataclasses.replace(own, rooms_train_shared=False)).train()
    out = regression_loss(apart, batch, StageConfig(1, 0.5, 0.5, 0.0, False), torch.Generator().manual_seed(0),
                          apart.null_goal, layout_weights=(1.0, 1.0))
    out.l_rooms.backward(retain_graph=True)
    assert apart.layout_up[0][0].weight.grad is not None and apart.room_head.weight.grad is not None
    assert all(p.grad is None for p in (*apart.down.parameters(), *apart.up.parameters()))
    rooms_own = apart.layout_up[0][0].weight.grad.clone()
    out.l_nav_all.backward()  # the every-goal fields still train the shared levels, and not the rooms' own
    assert apart.down[0][0].weight.grad is not None and apart.nav_all_head.weight.grad is not None
    assert torch.equal(apart.layout_up[0][0].weight.grad, rooms_own)


def test_the_goal_marks_plane_is_the_goal_s_own_channel_and_nothing_else():
    m = torch.zeros(3, NUM_MAP_CHANNELS, 16, 16)
    m[0, category_channel(2), 3, 4] = 1  # the first map's goal is marked
    m[1, category_channel(5), 7, 7] = 1  # the second's goal is 4: another goal's marks do not count
    m[2, category_channel(0), 1, 1] = 1  # the null goal reads no marks
    planes = goal_marks(m, torch.tensor([2, 4, 6]), 6)
    assert planes.shape == (3, 1, 16, 16)
    assert planes[0, 0, 3, 4] == 1 and planes[0].sum() == 1 and planes[1].sum() == 0 and planes[2].sum() == 0
    torch.manual_seed(0)
    marked = PotentialRegressor(dataclasses.replace(SMALL, goal_marks_plane=True)).eval()
    assert marked.down[0][0].weight.shape[1] == NUM_MAP_CHANNELS + 6 + 1
    goals = torch.tensor([2, 4, 6])
    with torch.no_grad():
        before = marked(m, goals)
        marked.down[0][0].weight[:, -1] += 1.0  # the plane's own weights reach only a map whose goal is marked
        after = marked(m, goals)
    assert not torch.allclose(before[0], after[0])
    assert torch.equal(before[1], after[1]) and torch.equal(before[2], after[2])
    plain = PotentialRegressor(SMALL)  # without the field the old checkpoints' shapes stay
    assert plain.down[0][0].weight.shape[1] == NUM_MAP_CHANNELS + 6


def test_resize_classes_keeps_each_block_s_main_class():
    from dipp.model.topodiff import resize_classes

    c = torch.tensor([[[1, 1, 2, 2], [1, 3, 2, 2], [255, 255, 4, 0], [255, 5, 0, 0]]])
    np.testing.assert_array_equal(resize_classes(c, 2, 8, 255)[0].numpy(), [[1, 2], [255, 0]])
    assert torch.equal(resize_classes(c, 4, 8, 255), c)
    assert resize_classes(c, 8, 8, 255).shape == (1, 8, 8)


def test_nav_source_all_reads_the_goal_s_entry_of_the_every_goal_head():
    torch.manual_seed(0)
    model = PotentialRegressor(LAYOUT).eval()
    m = torch.rand(3, NUM_MAP_CHANNELS, 16, 16)
    goals = torch.tensor([0, 4, 6])  # the last one is the null goal
    both = model.predict_layout(m, goals)
    model.config = dataclasses.replace(LAYOUT, nav_source="all")
    fields = model.predict(m, goals)
    assert torch.equal(fields[:, 0], both["fields"][:, 0])
    assert torch.equal(fields[0, 1], both["nav_all"][0, 0]) and torch.equal(fields[1, 1], both["nav_all"][1, 4])
    assert torch.equal(fields[2, 1], both["fields"][2, 1])  # no goal: the goal head's field
    with pytest.raises(ValueError, match="nav_source"):
        dataclasses.replace(SMALL, nav_source="all")


def test_nav_source_blend_mixes_the_every_goal_field_with_the_rooms_rates():
    from dipp.categories import CH_FIRST_CATEGORY, NUM_ROOM_CLASSES
    from dipp.eval.layout_quality import rates_field

    torch.manual_seed(0)
    model = PotentialRegressor(LAYOUT).eval()
    m = torch.rand(3, NUM_MAP_CHANNELS, 16, 16)
    m[0, CH_FIRST_CATEGORY + 1] = 0  # the couch is not on the first map; it is on the third
    goals = torch.tensor([1, 6, 1])
    both = model.predict_layout(m, goals)
    rates = np.linspace(0.0, 1.0, 6 * NUM_ROOM_CLASSES).reshape(6, NUM_ROOM_CLASSES)
    model.config = dataclasses.replace(LAYOUT, nav_source="blend", nav_rooms_weight=0.25,
                                       goal_room_rates=tuple(tuple(r) for r in rates))
    nav = model.predict(m, goals)[:, 1]
    rooms = rates_field(both["rooms"][0].numpy(), rates[1])
    expect = 0.75 * both["nav_all"][0, 1].numpy() + 0.25 * rooms / rooms.max()
    np.testing.assert_allclose(nav[0].numpy(), expect, atol=1e-5)
    assert torch.equal(nav[1], both["fields"][1, 1])  # no goal: the goal head's field
    assert torch.equal(nav[2], both["fields"][2, 1])  # the goal on the map: its own head's field
    with pytest.raises(ValueError, match="goal_room_rates"):
        dataclasses.replace(LAYOUT, nav_source="blend")
    with pytest.raises(ValueError, match="goal_room_rates must be"):
        dataclasses.replace(LAYOUT, goal_room_rates=((0.5,) * 3,) * 6)


def test_an_export_may_set_how_a_decision_reads_the_heads_but_not_the_network(tmp_path):
    import json

    from dipp.model.checkpoint import CONFIG_NAME, CheckpointError
    from dipp.model.inference import check_weights

    torch.manual_seed(0)
    PotentialRegressor(LAYOUT).save_pretrained(tmp_path / "lay")
    path = tmp_path / "lay" / CONFIG_NAME
    raw = json.loads(path.read_text())
    raw["model"].update(nav_source="blend", nav_rooms_weight=1.0, goal_room_rates=[[0.5] * 8] * 6)
    path.write_text(json.dumps(raw))
    check_weights(tmp_path / "lay")  # a decision setting: allowed
    raw["model"]["norm_num_groups"] = 8
    path.write_text(json.dumps(raw))
    with pytest.raises(CheckpointError, match="norm_num_groups"):
        check_weights(tmp_path / "lay")
