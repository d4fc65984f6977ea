from __future__ import annotations

import dataclasses
import os
import stat
import subprocess
import sys
import typing

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch.utils.data import Dataset

from dipp.config import DiffusionConfig, StageConfig, TrainConfig
from dipp.model import CheckpointError, SyntheticPairs, TopoDiff, make_scheduler, sample
from dipp.model.checkpoint import file_sha256, load_train_state, periodic_checkpoints, read_config
from dipp.model.losses import compute_loss
from dipp.model.presets import PRESETS
from dipp.train import PairCollator, TrainingDiverged, load_pairs, train, train_command
from dipp.train_options import train_configs
from dipp.validation import InputError, LockError

from .conftest import TINY, TINY_TRAIN


def _batch(n, seed=0):
    d = SyntheticPairs(n, 16, seed)
    return PairCollator(16, 19)([d[i] for i in range(n)])


def _stage2_loss(model, batch, **options):
    """One x0 stage-2 loss with fixed draws (seed 3, goal 6), so two calls differ only by ``options``."""
    sched = make_scheduler("ddpm", DiffusionConfig(prediction_type="sample"))
    return compute_loss(model, batch, TINY_TRAIN.stage2, sched, torch.Generator().manual_seed(3), 6, **options)


def test_stage1_zeroes_the_nav_loss_and_always_uses_the_null_goal(tiny_model):
    tiny_model.train()
    out = compute_loss(tiny_model, _batch(6), TINY_TRAIN.stage1, make_scheduler("ddpm", DiffusionConfig()),
                       torch.Generator().manual_seed(0), tiny_model.null_goal)
    assert out.goal.tolist() == [6] * 6
    assert torch.all(out.x0[:, 1] == -1)  # a potential of 0, in the model's [-1, 1] scale
    out.pred.retain_grad()
    out.loss.backward()
    assert torch.all(out.pred.grad[:, 1] == 0) and out.pred.grad[:, 0].abs().sum() > 0
    conv_out = tiny_model.unet.conv_out
    assert torch.all(conv_out.weight.grad[1] == 0) and torch.all(conv_out.bias.grad[1] == 0)
    assert out.loss.item() == pytest.approx(out.l_topo.item())  # lambda_topo = 1, L_nav left out
    assert float(out.l_nav) > 0  # still reported


def test_stage2_drops_the_goal_with_p_01(tiny_model):
    batch = _batch(64)
    sched = make_scheduler("ddpm", DiffusionConfig())
    nulls = 0
    with torch.no_grad():
        for i in range(4):
            out = compute_loss(tiny_model, batch, TINY_TRAIN.stage2, sched, torch.Generator().manual_seed(i), 6)
            nulls += int((out.goal == 6).sum())
            assert torch.all(out.x0[:, 1] == batch["target"][:, 1] * 2 - 1)  # nav channel kept
    assert 0.04 < nulls / 256 < 0.18
    assert float(out.loss) == pytest.approx(0.5 * float(out.l_topo) + 0.5 * float(out.l_nav))


def test_a_tiny_model_overfits_one_pair():
    """Loss falls more than tenfold and sampled fields correlate with the targets (~10 s)."""
    torch.manual_seed(0)
    model = TopoDiff(TINY)
    batch = _batch(1)
    rep = {k: v.repeat(8, *[1] * (v.ndim - 1)) for k, v in batch.items()}
    stage = StageConfig(1, 0.5, 0.5, 0.0, False)
    sched = make_scheduler("ddpm", DiffusionConfig())
    opt = torch.optim.AdamW(model.parameters(), lr=5e-3)

    def eval_loss():
        model.eval()
        with torch.no_grad():
            big = {k: v.repeat(32, *[1] * (v.ndim - 1)) for k, v in batch.items()}
            value = compute_loss(model, big, stage, sched, torch.Generator().manual_seed(99), 6).loss.item()
        model.train()
        return value

    before = eval_loss()
    for i in range(150):
        out = compute_loss(model, rep, stage, sched, torch.Generator().manual_seed(i), 6)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
    after = eval_loss()
    assert after < before / 10, (before, after)
    topo, nav = sample(model, batch["map"], batch["goal"], sampler="ddim", steps=20, guidance=None, seed=0)
    for field, ch in ((topo, 0), (nav, 1)):
        r = np.corrcoef(field[0].flatten().numpy(), batch["target"][0, ch].flatten().numpy())[0, 1]
        assert r > 0.5, (ch, r)


class _Killed(RuntimeError):
    pass


class _Faulty(Dataset):
    """Wraps a dataset; after ``after`` item reads it raises (a killed job) or returns NaN targets."""

    def __init__(self, base, after, mode):
        self.base, self.after, self.mode, self.reads = base, after, mode, 0

    def __len__(self):
        return len(self.base)

    def __getitem__(self, i):
        self.reads += 1
        item = self.base[i]
        if self.reads > self.after:
            if self.mode == "kill":
                raise _Killed("killed")
            item = dict(item, target=torch.full_like(item["target"], float("nan")))
        return item


VAL = SyntheticPairs(2, 16, seed=9)  # log images come from here, so item reads of the train set = steps * 4


def _weights(path, name):
    return load_file(str(path / name))


def test_resume_continues_step_counter_ema_and_data_order(tmp_path):
    data = SyntheticPairs(8, 16, seed=2)  # batch 4: 2 steps per epoch, 4 per stage
    cfg = dataclasses.replace(TINY_TRAIN, checkpoint_every_steps=2)
    full = train(data, tmp_path / "a", model_cfg=TINY, train_cfg=cfg, stage=1, val_data=VAL, progress=False)
    assert full.completed and full.step == 4
    # the same run, killed during its 4th step: the step-2 checkpoint survives and is resumed
    with pytest.raises(_Killed):
        train(_Faulty(data, after=13, mode="kill"), tmp_path / "b", model_cfg=TINY, train_cfg=cfg, stage=1,
              val_data=VAL, progress=False)
    assert [p.name for p in periodic_checkpoints(tmp_path / "b")] == ["stage1-step00000002"]
    with pytest.raises(FileExistsError, match="--resume"):
        train(data, tmp_path / "b", model_cfg=TINY, train_cfg=cfg, stage=1, progress=False)
    resumed = train(data, tmp_path / "b", model_cfg=TINY, train_cfg=cfg, stage=1, resume=True, val_data=VAL,
                    progress=False)
    assert resumed.completed and resumed.step == 4 and resumed.steps_this_call == 2
    state = load_train_state(tmp_path / "b" / "stage1-final")
    assert state["step"] == 4 and state["ema"]["num_updates"] == 4 and state["epoch"] == 2
    for name in ("model.safetensors", "ema.safetensors"):
        a, b = _weights(tmp_path / "a" / "stage1-final", name), _weights(tmp_path / "b" / "stage1-final", name)
        for k in a:
            torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=0, msg=f"{name}:{k}")
    # a resumed run with another model config is refused, naming the field
    other = dataclasses.replace(TINY, goal_embed_dim=4)
    with pytest.raises(CheckpointError, match="goal_embed_dim"):
        train(data, tmp_path / "b", model_cfg=other, train_cfg=cfg, stage=1, resume=True, progress=False)


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(tmp_path):
    data = SyntheticPairs(8, 16, seed=2)
    with pytest.raises(TrainingDiverged, match=r"non-finite loss.*step 3.*stage1-step00000002"):
        train(_Faulty(data, after=8, mode="nan"), tmp_path / "r", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1,
              val_data=VAL, progress=False)
    ck = periodic_checkpoints(tmp_path / "r")
    assert [p.name for p in ck] == ["stage1-step00000002"]
    assert not (tmp_path / "r" / "stage1-final").exists()
    model = TopoDiff.from_pretrained(ck[0])  # loads, hashes verified
    assert all(torch.isfinite(p).all() for p in model.parameters())
    assert file_sha256(ck[0] / "ema.safetensors")


def test_stage2_init_auto_none_and_the_curriculum(tmp_path):
    data = SyntheticPairs(8, 16, seed=2)
    with pytest.raises(CheckpointError, match="--init none"):
        train(data, tmp_path / "s2", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=2, progress=False)
    only2 = train(data, tmp_path / "s2", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=2, init="none", progress=False)
    assert only2.completed and only2.step == 4  # "Only Stage 2" counts from zero
    both = train(data, tmp_path / "both", model_cfg=TINY, train_cfg=TINY_TRAIN, stage="both",
                 val_data=SyntheticPairs(2, 16, 9), progress=False)
    assert both.step == 8 and both.checkpoint == tmp_path / "both" / "stage2-final"
    s1, s2 = (load_train_state(tmp_path / "both" / f"stage{s}-final") for s in (1, 2))
    assert (s1["stage"], s1["step"], s2["stage"], s2["step"]) == (1, 4, 2, 8)
    # the curriculum each model went through is recorded for reports (Table III)
    assert read_config(tmp_path / "both" / "stage2-final")["curriculum"] == "stage1+2"
    assert read_config(tmp_path / "both" / "stage1-final")["curriculum"] == "stage1"
    assert read_config(tmp_path / "s2" / "stage2-final")["curriculum"] == "stage2-only"
    more = train(data, tmp_path / "more", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=2,
                 init=str(tmp_path / "s2" / "stage2-final"), progress=False)
    assert read_config(more.checkpoint)["curriculum"] == "stage2-only"  # continuing keeps the curriculum
    assert any((tmp_path / "both" / "tb").iterdir())
    # evaluation loads the EMA weights of the run's final checkpoint
    assert TopoDiff.from_pretrained(tmp_path / "both").checkpoint_info == {
        "path": str(tmp_path / "both" / "stage2-final"), "weights": "ema", "stage": 2, "step": 8}


def test_train_command_on_synthetic_data(tmp_path):
    r = train_command("synthetic:4", str(tmp_path / "run"), preset="cpu", batch_size=2, max_steps=1, progress=False)
    assert not r.completed and r.step == 1
    assert r.checkpoint is not None and (r.checkpoint / "train_state.pt").is_file()
    assert len(load_pairs("synthetic:3", 32)) == 3
    with pytest.raises(ValueError, match="synthetic:N"):
        load_pairs("synthetic:x", 32)


def test_a_time_budget_stops_with_a_checkpoint_and_the_training_time_adds_up(tmp_path, monkeypatch):
    data = SyntheticPairs(8, 16, seed=2)
    clock = iter(range(0, 10**6, 40))  # every reading of the clock is 40 s later: the budget ends soon
    monkeypatch.setattr("dipp.train.time.monotonic", lambda: float(next(clock)))
    first = train(data, tmp_path / "r", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, progress=False,
                  max_minutes=2.0)
    assert not first.completed and 1 <= first.step < 4
    spent = read_config(first.checkpoint)["train_seconds"]
    assert spent > 0
    rest = train(data, tmp_path / "r", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, resume=True, progress=False)
    assert rest.completed and rest.step == 4
    assert read_config(rest.checkpoint)["train_seconds"] > spent  # the resumed call's time is added
    for bad in (0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="--max-minutes"):
            train(data, tmp_path / "x", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, progress=False, max_minutes=bad)
    assert not (tmp_path / "x").exists()  # refused before the run folder was made


def test_resume_with_more_epochs_extends_a_finished_stage(tmp_path):
    data = SyntheticPairs(8, 16, seed=2)
    first = train(data, tmp_path / "r", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, progress=False)
    assert first.step == 4 and read_config(first.checkpoint)["epoch"] == 2
    longer = dataclasses.replace(TINY_TRAIN, stage1=dataclasses.replace(TINY_TRAIN.stage1, epochs=3))
    same = train(data, tmp_path / "r", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, resume=True, progress=False)
    assert same.step == 4 and same.steps_this_call == 0  # nothing more asked: nothing done
    more = train(data, tmp_path / "r", model_cfg=TINY, train_cfg=longer, stage=1, resume=True, progress=False)
    assert more.steps_this_call == 2 and more.step == 6
    state = load_train_state(tmp_path / "r" / "stage1-final")
    assert (state["epoch"], state["step"], state["complete"]) == (3, 6, True)
    # a Stage 2 started from the shorter Stage 1 would rest on stale weights: refused
    train(data, tmp_path / "b", model_cfg=TINY, train_cfg=TINY_TRAIN, stage="both", progress=False)
    with pytest.raises(ValueError, match="Stage 2 already started from it"):
        train(data, tmp_path / "b", model_cfg=TINY, train_cfg=longer, stage="both", resume=True, progress=False)


@pytest.mark.parametrize("prediction", ["epsilon", "sample", "v_prediction"])
def test_the_loss_aims_at_what_the_scheduler_says_the_network_predicts(tiny_model, prediction):
    sched = make_scheduler("ddpm", DiffusionConfig(prediction_type=prediction))
    with torch.no_grad():
        out = compute_loss(tiny_model, _batch(4), TINY_TRAIN.stage2, sched, torch.Generator().manual_seed(0), 6)
    expected = {"epsilon": out.noise, "sample": out.x0,
                "v_prediction": sched.get_velocity(out.x0, out.noise, out.t)}[prediction]
    torch.testing.assert_close(out.target, expected)
    manual = ((out.pred - expected) ** 2).mean(dim=(0, 2, 3))
    assert float(out.l_topo) == pytest.approx(float(manual[0]), rel=1e-5)


def test_min_snr_weights_cap_the_x0_weight_at_gamma():
    from dipp.model.losses import min_snr_weights

    sched = make_scheduler("ddpm", DiffusionConfig())
    t = torch.tensor([0, 100, 500, 999])
    ac = sched.alphas_cumprod[t]
    snr = ac / (1 - ac)
    w_x0 = min_snr_weights(sched, t, 5.0, "sample")
    torch.testing.assert_close(w_x0, torch.clamp(snr, max=5.0))
    assert w_x0[0] == 5.0 and w_x0[-1] < 1e-3  # the nearly clean step is capped, the noisiest barely counts
    # the same weight expressed for an epsilon loss (||eps||² = SNR ||x0||²) and a v loss
    torch.testing.assert_close(min_snr_weights(sched, t, 5.0, "epsilon") * snr, w_x0)
    torch.testing.assert_close(min_snr_weights(sched, t, 5.0, "v_prediction") * (snr + 1), w_x0)
    x0_sched = make_scheduler("ddpm", DiffusionConfig(prediction_type="sample"))
    with torch.no_grad():
        torch.manual_seed(0)
        model = TopoDiff(TINY)
        plain = compute_loss(model, _batch(4), TINY_TRAIN.stage2, x0_sched, torch.Generator().manual_seed(1), 6)
        weighted = compute_loss(model, _batch(4), TINY_TRAIN.stage2, x0_sched, torch.Generator().manual_seed(1), 6,
                                snr_gamma=5.0)
    assert torch.equal(plain.t, weighted.t) and float(plain.loss) != pytest.approx(float(weighted.loss))


def test_a_top_t_fraction_trains_that_share_at_the_last_timestep_and_leaves_the_rest_alone(tiny_model):
    from dipp.config import TrainConfig

    batch = _batch(4)
    big = {k: v.repeat(64, *([1] * (v.dim() - 1))) for k, v in batch.items()}  # 256 samples
    with torch.no_grad():
        plain = _stage2_loss(tiny_model, big)
        again = _stage2_loss(tiny_model, big, top_t_fraction=0.0)
        top = _stage2_loss(tiny_model, big, top_t_fraction=0.5)
    assert torch.equal(plain.t, again.t)  # off: the paper recipe's draws, untouched
    at_top = top.t == 999
    assert 0.38 < float(at_top.float().mean()) < 0.62
    torch.testing.assert_close(top.t[~at_top], plain.t[~at_top])  # the others keep their uniform draws
    with pytest.raises(ValueError, match="top_t_fraction"):
        TrainConfig(top_t_fraction=1.5)


def test_training_goes_on_from_an_inference_export(tmp_path):
    from dipp.model.checkpoint import export_inference

    data = SyntheticPairs(8, 16, seed=2)
    first = train(data, tmp_path / "a", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=2, init="none", progress=False)
    export_inference(tmp_path / "a", tmp_path / "shipped")
    assert not (tmp_path / "shipped" / "model.safetensors").exists()
    more = train(data, tmp_path / "b", model_cfg=TINY, train_cfg=TINY_TRAIN, stage=2, init=str(tmp_path / "shipped"),
                 progress=False)
    assert more.completed and read_config(more.checkpoint)["init"] == str(tmp_path / "shipped")
    assert read_config(more.checkpoint)["train_seconds"] >= read_config(first.checkpoint)["train_seconds"]


def test_set_overrides_change_one_field_and_refuse_unknown_ones():
    from dipp.model.presets import apply_overrides, preset_configs

    model, diffusion, train_cfg = preset_configs("cpu-paper")
    out = apply_overrides({"model": model, "diffusion": diffusion, "train": train_cfg},
                          ["model.goal_planes=true", "diffusion.prediction_type=sample", "train.snr_gamma=5",
                           "train.stage2.epochs=3", "model.block_out_channels=[16, 32, 32]"])
    assert out["model"].goal_planes and out["diffusion"].prediction_type == "sample"
    assert out["train"].snr_gamma == 5 and out["train"].stage2.epochs == 3
    assert out["model"].block_out_channels == (16, 32, 32)
    assert dataclasses.replace(out["model"], goal_planes=False, block_out_channels=model.block_out_channels) == model
    for bad, match in (("model.nope=1", "no field"), ("weights.x=1", "SECTION"), ("model.input_size", "SECTION"),
                       ("diffusion.prediction_type=x0", "prediction_type"), ("model.input_size=33", "divisible")):
        with pytest.raises(ValueError, match=match):
            apply_overrides({"model": model, "diffusion": diffusion, "train": train_cfg}, [bad])


def test_train_command_applies_set_and_records_it(tmp_path):
    r = train_command("synthetic:4", str(tmp_path / "run"), preset="cpu-paper", batch_size=2, max_steps=1,
                      progress=False, settings=["model.goal_planes=true", "diffusion.prediction_type=sample"])
    raw = read_config(r.checkpoint)
    assert raw["model"]["goal_planes"] and raw["diffusion"]["prediction_type"] == "sample"
    assert raw["kind"] == "diffusion"


def test_an_unseen_cell_weight_counts_the_unexplored_cells_more_in_both_kinds_of_loss(tiny_model):
    from dipp.categories import CH_EXPLORED
    from dipp.config import RegressorConfig, TrainConfig
    from dipp.model.losses import regression_loss
    from dipp.model.regressor import PotentialRegressor

    batch = _batch(4)
    batch["map"][:, CH_EXPLORED] = 0
    batch["map"][:, CH_EXPLORED, :, :8] = 1  # the left half explored
    with torch.no_grad():
        plain = _stage2_loss(tiny_model, batch)
        one = _stage2_loss(tiny_model, batch, unseen_cell_weight=1.0)
        three = _stage2_loss(tiny_model, batch, unseen_cell_weight=3.0)
    assert float(one.loss) == float(plain.loss)  # 1: the plain mean
    err = (three.pred - three.target) ** 2
    w = torch.ones_like(err[:, :1])
    w[..., 8:] = 3.0
    per = (err * w).sum(dim=(2, 3)) / w.sum(dim=(2, 3))
    assert float(three.l_nav) == pytest.approx(float(per[:, 1].mean()), rel=1e-5)
    assert float(three.l_topo) == pytest.approx(float(per[:, 0].mean()), rel=1e-5)
    torch.manual_seed(0)
    reg = PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4))
    r1 = regression_loss(reg, batch, TINY_TRAIN.stage2, torch.Generator().manual_seed(3), 6)
    r3 = regression_loss(reg, batch, TINY_TRAIN.stage2, torch.Generator().manual_seed(3), 6, unseen_cell_weight=3.0)
    err = (r3.pred - r3.target).detach() ** 2
    per = (err * w).sum(dim=(2, 3)) / w.sum(dim=(2, 3))
    assert float(r3.l_nav) == pytest.approx(float(per[:, 1].mean()), rel=1e-5)
    assert float(r1.l_nav) == pytest.approx(float(err[:, 1].mean()), rel=1e-5)
    with pytest.raises(ValueError, match="unseen_cell_weight"):
        TrainConfig(unseen_cell_weight=0.0)


def test_a_second_training_into_a_run_folder_is_refused_naming_the_holder(tmp_path):
    run = tmp_path / "run"
    code = ("import sys, time; from dipp.validation import folder_lock\n"
            "with folder_lock(sys.argv[1], 'dipp train'):\n    print('held', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockError, match=rf"\.dipp\.lock: in use by another writer \(pid {holder.pid} dipp train"):
            train(SyntheticPairs(8, 16, seed=2), run, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, progress=False)
        assert not (run / "checkpoints").exists()
    finally:
        holder.kill()
        holder.wait()
    # the kernel dropped the killed holder's lock: the folder trains again
    assert train(SyntheticPairs(8, 16, seed=2), run, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, max_steps=1,
                 progress=False).step == 1


def test_the_same_seed_and_steps_give_byte_identical_weight_files_with_the_umask_mode(tmp_path):
    old = os.umask(0o027)
    try:
        for name in ("a", "b"):
            train(SyntheticPairs(8, 16, seed=2), tmp_path / name, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1,
                  max_steps=3, progress=False)
    finally:
        os.umask(old)
    a, b = (tmp_path / name / "checkpoints" / "stage1-step00000003" for name in ("a", "b"))
    for f in ("model.safetensors", "ema.safetensors"):
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
        assert stat.S_IMODE((a / f).stat().st_mode) == 0o640  # 0666 less the umask, as every other file
    assert read_config(a)["files"]["model.safetensors"] == read_config(b)["files"]["model.safetensors"]
    assert stat.S_IMODE((a / "config.json").stat().st_mode) == 0o640


def test_resume_removes_what_a_killed_checkpoint_write_left(tmp_path):
    data, run = SyntheticPairs(8, 16, seed=2), tmp_path / "run"
    train(data, run, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, progress=False)
    final = run / "stage1-final"
    expected = final.joinpath("ema.safetensors").read_bytes()
    # killed while replacing the final checkpoint: the old one moved aside, the new one half written
    os.replace(final, run / ".old-stage1-final-0badc0de")
    for half in (run / ".tmp-stage1-final-12345678", run / "checkpoints" / ".tmp-stage1-step00000004-9abcdef0"):
        half.mkdir()
        (half / "model.safetensors").write_bytes(b"\0" * 1000)
    again = train(data, run, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, resume=True, progress=False)
    assert again.completed and again.steps_this_call == 0 and again.checkpoint == final
    assert final.joinpath("ema.safetensors").read_bytes() == expected  # put back, not trained again
    left = [p.name for p in (*run.iterdir(), *(run / "checkpoints").iterdir()) if p.name.startswith((".tmp", ".old"))]
    assert left == []


def test_options_are_checked_before_any_work_and_a_missing_run_is_not_resumed(tmp_path):
    out = tmp_path / "run"
    for settings, match in ((["train.learning_rate=abc"], r"train\.learning_rate: must be a number"),
                            (["train.learning_rate=NaN"], r"train\.learning_rate: must be a finite number"),
                            (["train.grad_clip_norm=abc"], r"train\.grad_clip_norm: must be a number")):
        with pytest.raises(InputError, match=match):
            train_command("synthetic:4", str(out), preset="cpu-paper", max_steps=1, settings=settings, progress=False)
    for bad in (0, -1):
        with pytest.raises(ValueError, match="--max-steps: must be an integer >= 1"):
            train_command("synthetic:4", str(out), preset="cpu-paper", max_steps=bad, progress=False)
    with pytest.raises(InputError, match="no such run to resume"):
        train_command("synthetic:4", str(out), preset="cpu-paper", max_steps=1, resume=True, progress=False)
    with pytest.raises(InputError, match="no such run to resume"):
        train(SyntheticPairs(8, 16, seed=2), out, model_cfg=TINY, train_cfg=TINY_TRAIN, stage=1, resume=True,
              progress=False)
    assert not out.exists()  # no empty run folder left behind


def test_every_numeric_training_field_has_a_range():
    """A field added to TrainConfig without a range check would take any number: -1 must be refused."""
    hints = typing.get_type_hints(TrainConfig)
    numeric = [f.name for f in dataclasses.fields(TrainConfig)
               if float in (hints[f.name], *typing.get_args(hints[f.name])) or hints[f.name] is int]
    assert len(numeric) >= 18
    for name in numeric:
        with pytest.raises(InputError, match=rf"--set 'train\.{name}=-1': train\.{name}: .*must be"):
            train_configs("cpu", settings=[f"train.{name}=-1"])
    for preset in PRESETS:  # every preset's own values pass
        train_configs(preset)
    model, _, cfg = train_configs("cpu-paper", 0.5, "bf16", 2, 7, ["train.snr_gamma=5", "model.goal_planes=true"])
    assert (cfg.mixed_precision, cfg.batch_size, cfg.seed, cfg.snr_gamma, model.goal_planes) == ("bf16", 2, 7, 5, True)
