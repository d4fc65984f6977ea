"""Fig. 5-style episode pictures: per-step video frames and the summary PNG."""

from __future__ import annotations

import math

import imageio.v3 as iio
import numpy as np
import pytest

from dipp.agents.dipp import DippAgent, OraclePotentials
from dipp.agents.fbe import FrontierAgent
from dipp.config import ModelConfig
from dipp.sim.env import ObjectNavEnv
from dipp.viz.episode_plot import (
    NODE_RGB,
    TARGET_RGB,
    EpisodeRecorder,
    heat_lut,
    legend_strip,
    mp4_available,
    record_episode,
)
from tests.agents.helpers import episode


def test_record_episode_writes_gif_and_summary(flat, tmp_path):
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    agent = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier", name="oracle-potential")
    env = ObjectNavEnv(flat)
    gif, png = tmp_path / "ep.gif", tmp_path / "ep.png"
    info, rec = record_episode(env, agent, ep, video=gif, summary=png, every=3)
    assert len(rec) == math.ceil(info["steps"] / 3)
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] == len(rec) and frames.ndim == 4
    assert png.stat().st_size > 10_000
    # one frame: [view | map | Û_topo + graph]; the graph's yellow nodes and the heatmap are drawn
    p = rec.panels(len(rec) - 1)
    assert p["map"].shape == p["topo"].shape
    assert np.all(p["topo"] == NODE_RGB, axis=-1).sum() > 10
    greens = heat_lut()[128:]
    assert np.isin(p["topo"].reshape(-1, 3) @ [1, 256, 65536], greens @ [1, 256, 65536]).mean() > 0.05
    f0, f1 = rec.frame(0), rec.frame(len(rec) - 1)
    assert f0.shape == f1.shape  # every frame on the same box
    # the legend names every mark drawn, the colours of the map and the objects the map shows
    legend = {label: (mark, rgb) for label, mark, rgb in rec.legend()}
    assert legend["current target (node or goal estimate)"] == ("ring", TARGET_RGB)
    assert legend["graph node"] == ("dot", NODE_RGB)
    marks = {"unexplored", "explored", "obstacle", "trajectory", "agent, pointing where it faces", "graph edge",
             "Û_topo, low to high", "goal object's outline", "current target (node or goal estimate)", "graph node"}
    assert marks <= set(legend) and set(legend) - marks  # and the object categories on the map
    strip = legend_strip(rec.legend(), f1.shape[1])
    assert np.array_equal(f1[-strip.shape[0]:], strip)  # under every video frame


def test_recorder_without_potentials_and_mp4(flat, tmp_path):
    ep = episode(flat, (3.0, 6.0), math.atan2(2.4, -1.0), "couch")
    env = ObjectNavEnv(flat)
    agent = FrontierAgent()
    obs, _ = env.reset(options={"episode": ep})
    agent.reset(ep)
    rec = EpisodeRecorder()
    for _ in range(4):
        a = agent.act(obs)
        rec.add(obs, agent)
        obs, *_ = env.step(a)
    frame = rec.frame(0)
    assert len(rec) == 4 and frame.shape[0] == rec.height + 18 + legend_strip(rec.legend(), frame.shape[1]).shape[0]
    with pytest.raises(ValueError, match=".gif or .mp4"):
        rec.save_video(tmp_path / "x.avi")
    if mp4_available():
        out = rec.save_video(tmp_path / "ep.mp4", fps=4)
        assert out.stat().st_size > 1000
    with pytest.raises(ValueError, match="no frames"):
        EpisodeRecorder().save_summary(tmp_path / "none.png")
