"""Training on several processes (torchrun, CPU / gloo) is the same training as on one with the
same global batch: the data is sharded, gradients are averaged, one process writes."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from dipp.model.checkpoint import EMA_WEIGHTS, MODEL_WEIGHTS, load_train_state, load_weights, read_config

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent("""
    import dataclasses, sys
    from dipp.model import SyntheticPairs
    from dipp.train import train
    from tests.model.conftest import TINY, TINY_TRAIN

    out, batch, max_steps, resume = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4] == "resume"
    cfg = dataclasses.replace(TINY_TRAIN, batch_size=batch, stage1=dataclasses.replace(TINY_TRAIN.stage1, epochs=2),
                              checkpoint_every_steps=1000, log_every_steps=1000)
    train(SyntheticPairs(16, 16, seed=2), out, model_cfg=TINY, train_cfg=cfg, stage=1, progress=False,
          max_steps=None if max_steps == "all" else int(max_steps), resume=resume)
""")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(script: Path, out: Path, batch: int, processes: int, max_steps="all", resume=False) -> None:
    args = [str(out), str(batch), str(max_steps), "resume" if resume else "fresh"]
    if processes == 1:
        cmd = [sys.executable, str(script), *args]
    else:
        cmd = [sys.executable, "-m", "torch.distributed.run", f"--nproc_per_node={processes}",
               f"--master_port={free_port()}", "--master_addr=127.0.0.1", str(script), *args]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]


def weights(ckpt: Path) -> dict[str, torch.Tensor]:
    raw = read_config(ckpt)
    return {**{f"model.{k}": v for k, v in load_weights(ckpt, MODEL_WEIGHTS, raw).items()},
            **{f"ema.{k}": v for k, v in load_weights(ckpt, EMA_WEIGHTS, raw).items()}}


def assert_same(a: Path, b: Path) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    worst = max(float((wa[k] - wb[k]).abs().max()) for k in wa)
    assert worst < 1e-4, worst


@pytest.mark.slow
def test_two_processes_train_as_one_with_the_same_global_batch(tmp_path):
    script = tmp_path / "train_tiny.py"
    script.write_text(SCRIPT)
    run(script, tmp_path / "one", batch=4, processes=1)
    run(script, tmp_path / "two", batch=2, processes=2)
    one, two = tmp_path / "one" / "stage1-final", tmp_path / "two" / "stage1-final"
    s1, s2 = load_train_state(one), load_train_state(two)
    # 16 pairs: 4 steps per epoch either way, half the 8 that one process takes at a batch of 2
    assert (s1["steps_per_epoch"], s2["steps_per_epoch"]) == (4, 4)
    assert (s2["processes"], s2["samples_per_step"], s2["step"]) == (2, 4, 8)
    assert_same(one, two)
    # one run, one writer: a single periodic checkpoint folder set and one TensorBoard log
    assert len(list((tmp_path / "two" / "tb").iterdir())) == 1
    # stopped on two processes, resumed on one: the same weights as the run that never stopped
    run(script, tmp_path / "moved", batch=2, processes=2, max_steps=3)
    run(script, tmp_path / "moved", batch=4, processes=1, resume=True)
    assert_same(one, tmp_path / "moved" / "stage1-final")
