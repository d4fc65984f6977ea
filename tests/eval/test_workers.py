"""The spawn pool the evaluation runs its episodes on."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_finished_pool_leaves_no_semaphore_behind(tmp_path):
    """Each worker makes a lock as tqdm does (a named semaphore when processes are spawned): the
    workers must exit by themselves, not be terminated, or Python warns at exit of leaked semaphores."""
    (tmp_path / "work.py").write_text(textwrap.dedent("""
        import time
        from multiprocessing.util import Finalize

        from tqdm import tqdm

        def square(x):
            list(tqdm(range(2), disable=True))  # makes tqdm's multiprocessing lock in the worker
            # a worker slow to exit (one holding a model is): its exit runs this before the lock's cleanup
            Finalize(None, time.sleep, args=(0.5,), exitpriority=10)
            return x * x
    """))
    (tmp_path / "main.py").write_text(textwrap.dedent("""
        from dipp.eval.workers import pool_results
        from work import square

        if __name__ == "__main__":
            print(sorted(pool_results(square, [1, 2, 3, 4], 2)))
    """))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(ROOT / "src")])}
    r = subprocess.run([sys.executable, str(tmp_path / "main.py")], capture_output=True, text=True, env=env,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[1, 4, 9, 16]"
    assert "leaked" not in r.stderr, r.stderr
