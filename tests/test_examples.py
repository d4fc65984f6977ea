import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_ppo_example_trains_and_logs_learning_curves(tmp_path):
    pytest.importorskip("stable_baselines3", reason="the rl extra: pip install -e '.[rl]'")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = subprocess.run([sys.executable, str(ROOT / "examples" / "ppo_objectnav.py"), "--steps", "512",
                          "--houses", "3", "--logdir", str(tmp_path)], capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "trained 512 steps" in out.stdout
    assert (tmp_path / "ppo_objectnav.zip").is_file()
    (run,) = (tmp_path).glob("ppo_*/")
    events = EventAccumulator(str(run))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean", "rollout/success_rate", "train/value_loss"} <= tags
    assert len(events.Scalars("rollout/ep_rew_mean")) == 2  # one point per update: 512 / (2 envs x 128)
