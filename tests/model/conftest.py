"""Shared fixtures of the model tests: a tiny Topo-Diff that trains in seconds on 2 CPU cores."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dipp.categories import NUM_MAP_CHANNELS
from dipp.config import ModelConfig, StageConfig, TrainConfig
from dipp.model import SyntheticPairs, TopoDiff
from dipp.train import PairCollator

TINY = ModelConfig(input_size=16, block_out_channels=(16, 32), cross_attention_levels=(False, True),
                   layers_per_block=1, norm_num_groups=8, attention_heads=2, cross_attention_dim=16,
                   context_tokens=2, encoder_widths=(8, 8, 16, 16), encoder_pool=1, map_feature_dim=32,
                   goal_embed_dim=8, context_hidden_dim=32)

# a short curriculum with every cadence small enough to be exercised
TINY_TRAIN = dataclasses.replace(
    TrainConfig.cpu(), stage1=StageConfig(2, 1.0, 0.0, 1.0, True), stage2=StageConfig(2, 0.5, 0.5, 0.1, False),
    batch_size=4, checkpoint_every_steps=2, sample_every_steps=1000, log_every_steps=1, num_log_samples=2,
    log_sampler_steps=2)


@pytest.fixture(autouse=True)
def _one_thread():
    # tiny models gain nothing from a second thread, and lose much when the cores are shared
    torch.set_num_threads(1)


@pytest.fixture
def tiny_model() -> TopoDiff:
    torch.manual_seed(0)
    return TopoDiff(TINY).eval()


def layout_batch(n: int = 8, seed: int = 0) -> dict[str, torch.Tensor]:
    """Synthetic pairs whose room classes and every-goal fields follow from the map, at the model grid."""
    d = SyntheticPairs(n, 16, seed)
    batch = PairCollator(16, NUM_MAP_CHANNELS)([d[i] for i in range(n)])
    batch["rooms"] = 1 + (batch["map"][:, 0] > 0.5).long() + 2 * (batch["map"][:, 1] > 0.5).long()
    batch["nav_all"] = batch["target"][:, 1:2].repeat(1, 6, 1, 1) * torch.linspace(0.2, 1.0, 6)[None, :, None, None]
    batch["nav_known"] = torch.ones(n, 6, dtype=torch.bool)
    return batch
