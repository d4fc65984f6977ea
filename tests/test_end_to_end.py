"""Slow end-to-end checks (pytest -m slow; CI runs them at this small size)."""

import json

import imageio.v2 as imageio
import pytest
from typer.testing import CliRunner

from dipp.cli import app

pytestmark = pytest.mark.slow
runner = CliRunner()


def test_scenes_tour_writes_the_picture_and_the_video(tmp_path):
    r = runner.invoke(app, ["scenes", "tour", "--out", str(tmp_path), "--steps", "40"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "topdown.png").stat().st_size > 10_000
    video = next(p for p in tmp_path.iterdir() if p.suffix in (".mp4", ".gif"))
    frames = sum(1 for _ in imageio.get_reader(video))  # len() of an ffmpeg reader is inf
    assert frames >= 40


def test_scenes_to_dataset_to_checkpoint_to_samples(tmp_path):
    from dipp.model import TopoDiff, sample

    scenes, ds, run = tmp_path / "scenes", tmp_path / "ds", tmp_path / "run"
    r = runner.invoke(app, ["scenes", "generate", "--out", str(scenes), "--count", "3", "--seed", "7"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["dataset", "build", "--scenes", str(scenes), "--out", str(ds), "--samples", "40"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train", "--data", str(ds), "--out", str(run), "--max-steps", "2"])
    assert r.exit_code == 0, r.output
    model = TopoDiff.from_pretrained(run)
    from dipp.data.dataset import PairDataset

    pair = PairDataset(ds, split="val", augment=False)[0]
    topo, nav = sample(model, pair["map"], int(pair["goal"]), steps=2, seed=0)
    assert topo.shape == nav.shape == (model.config.input_size, model.config.input_size)


def test_demo_runs_the_shipped_checkpoint_and_writes_the_report(tmp_path):
    from dipp.model.checkpoint import SHIPPED_CHECKPOINT

    assert (SHIPPED_CHECKPOINT / "ema.safetensors").is_file(), "the shipped checkpoint is missing"
    r = runner.invoke(app, ["demo", "--out", str(tmp_path), "--workers", "2", "--no-video"])
    assert r.exit_code == 0, r.output
    assert "| **mean of 6** |" in r.output
    report = (tmp_path / "REPORT.md").read_text()
    assert "![episode](episode.png)" in report and (tmp_path / "episode.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "eval" / "summary.json").read_text())
    assert summary["complete"] and summary["n"] == 6 and summary["n_errors"] == 0
