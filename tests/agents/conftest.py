"""Shared fixtures of the agent tests: the example flat as a World and a freshly initialised
(untrained) cpu-preset Topo-Diff checkpoint."""

from __future__ import annotations

import pytest
import torch

from dipp.config import ModelConfig, RegressorConfig
from dipp.model import TopoDiff
from dipp.model.regressor import PotentialRegressor
from dipp.sim.world import load_world
from tests.conftest import EXAMPLE_SCENE


@pytest.fixture(autouse=True)
def _one_thread():
    # the tiny untrained model gains nothing from a second thread on 2 shared cores
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def flat():
    return load_world(EXAMPLE_SCENE)


@pytest.fixture(scope="session")
def untrained_checkpoint(tmp_path_factory):
    """A freshly initialised cpu-preset model: what a DIPP agent runs before any training."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "untrained-cpu"
    TopoDiff(ModelConfig.cpu()).save_pretrained(path)
    return path


@pytest.fixture(scope="session")
def untrained_regression(tmp_path_factory):
    """A freshly initialised regression twin (the preset's layout)."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "untrained-regress"
    PotentialRegressor(RegressorConfig()).save_pretrained(path)
    return path
