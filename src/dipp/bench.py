"""``dipp bench``: the speed figures of each stage, by running the scripts under benchmarks/ in
their quick settings one after another. The scripts print more with their own options.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

# (script, arguments for a quick run), in pipeline order
QUICK_RUNS: list[tuple[str, list[str]]] = [
    ("bench_sensor.py", ["--frames", "300"]),
    ("bench_sim.py", []),
    ("bench_gym.py", ["--steps", "100"]),
    ("bench_procgen.py", ["--count", "20"]),
    ("bench_big_scene.py", ["--objects", "20000"]),
    ("bench_mapping.py", ["--houses", "1"]),
    ("bench_potentials.py", []),
    ("bench_planning.py", ["--repeat", "10"]),
    ("bench_agent.py", ["--timing-steps", "100"]),
    ("bench_sampling.py", ["--quick", "--threads", "1"]),
]


def one_core() -> None:
    """Pin numeric libraries to one thread so figures are per core."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def benchmarks_dir() -> Path:
    here = Path(__file__).resolve().parents[2] / "benchmarks"
    if not here.is_dir():
        raise FileNotFoundError("dipp bench runs the scripts in the repository's benchmarks/ folder; "
                                "install from a clone with 'pip install -e .'")
    return here


def run_all(stages: list[str] | None = None) -> Iterator[str]:
    folder = benchmarks_dir()
    for script, args in QUICK_RUNS:
        name = script.removeprefix("bench_").removesuffix(".py")
        if stages and name not in stages:
            continue
        yield f"== {name} ({script} {' '.join(args)})"
        proc = subprocess.run([sys.executable, str(folder / script), *args], capture_output=True, text=True)
        yield from proc.stdout.rstrip().splitlines()
        if proc.returncode != 0:
            yield f"   failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}"
