"""Topo-Diff (paper Sec. IV-C): map encoder, conditional UNet, CFG samplers, EMA and checkpoints."""

from dipp.model.checkpoint import CheckpointError, resolve_checkpoint
from dipp.model.ema import EMA
from dipp.model.encoder import BasicBlock, ResNet18Encoder
from dipp.model.sampling import SAMPLERS, make_scheduler, sample
from dipp.model.synthetic import SyntheticPairs
from dipp.model.topodiff import TopoDiff, resize_field, resize_map

__all__ = [
    "BasicBlock", "CheckpointError", "EMA", "ResNet18Encoder", "SAMPLERS", "SyntheticPairs", "TopoDiff",
    "make_scheduler", "resize_field", "resize_map", "resolve_checkpoint", "sample",
]
