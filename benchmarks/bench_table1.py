"""What Table I on val-v2 costs: the five agents of the speed target (FBE, DIPP-hier, DIPP-fusion, the
twin's agent, the oracle potential), each a ``dipp eval`` with ``--workers W``, one after another, and
the wall time of each and of all. Every run is compared, episode by episode, with the Table I run it
repeats (RESULTS.md): how many of the shared episodes end the same way in the same number of steps,
and the paired difference in SR and SPL (so a speed-up that changes no action shows all of them the
same, and one that does shows what it costs).

    python benchmarks/bench_table1.py --out DIR [--workers 2] [--per-category K] [--agents fbe,...]

Rerun the same command to go on: ``dipp eval`` resumes a run's folder, and the wall time of every
call is added up in DIR/timing.json (written atomically), which says when a run took more than one
call, and how many calls were killed before they ended (``cut_off``: their time is not in the total).
``--per-category K`` takes the first K episodes of each goal (a quick look: 1 is 6 episodes).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from dipp.eval.report_common import load_run
from dipp.eval.report_pairs import fmt_diff, paired_difference
from dipp.fileio import atomic_write_text
from dipp.model.checkpoint import SHIPPED_CHECKPOINT, SHIPPED_REGRESSION
from dipp.sim.valsets import shipped

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
# run name: (agent, checkpoint or None, the Table I run it repeats)
RUNS = {
    "fbe": ("fbe", None, RESULTS / "eval-v2-c2f" / "fbe"),
    "dipp-hier-layout": ("dipp-hier", SHIPPED_CHECKPOINT, RESULTS / "eval-v2-layout" / "dipp-hier-layout"),
    "dipp-fusion-layout": ("dipp-fusion", SHIPPED_CHECKPOINT, RESULTS / "eval-v2-layout" / "dipp-fusion-layout"),
    "dipp-regress-layout": ("dipp-regress", SHIPPED_REGRESSION, RESULTS / "eval-v2-rooms" / "dipp-regress-layout"),
    "oracle-potential": ("oracle-potential", None, RESULTS / "eval-v2-c2f" / "oracle-potential"),
}


def eval_command(name: str, out: Path, workers: int, per_category: int | None) -> list[str]:
    agent, checkpoint, _ = RUNS[name]
    cmd = [sys.executable, "-m", "dipp.cli", "eval", "--agent", agent, "--episodes",
           str(shipped("v2") / "episodes.json.gz"), "--out", str(out / name), "--workers", str(workers)]
    if checkpoint is not None:
        cmd += ["--checkpoint", str(checkpoint)]
    if per_category is not None:
        cmd += ["--per-category", str(per_category)]
    return cmd


def same_episodes(run: Path, reference: Path) -> tuple[int, int]:
    """(episodes ending the same way in the same steps, episodes shared) between two run folders."""
    def read(p: Path) -> dict:
        rows = (json.loads(line) for line in (p / "episodes.jsonl").read_text().splitlines() if line.strip())
        return {(r["scene"], r["id"]): (r["success"], r["steps"]) for r in rows}

    a, b = read(run), read(reference)
    shared = a.keys() & b.keys()
    return sum(a[k] == b[k] for k in shared), len(shared)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--per-category", type=int, default=None)
    ap.add_argument("--agents", default=",".join(RUNS), help=f"runs of {', '.join(RUNS)}")
    args = ap.parse_args()
    names = [n.strip() for n in args.agents.split(",") if n.strip()]
    unknown = [n for n in names if n not in RUNS]
    if unknown:
        raise SystemExit(f"--agents: unknown {', '.join(unknown)}; expected some of {', '.join(RUNS)}")
    args.out.mkdir(parents=True, exist_ok=True)
    timing_path = args.out / "timing.json"
    timing = json.loads(timing_path.read_text()) if timing_path.is_file() else {}
    for name in names:
        done = (args.out / name / "summary.json").is_file() and timing.get(name, {}).get("complete")
        if done:
            continue
        cmd = eval_command(name, args.out, args.workers, args.per_category)
        print(f"== {name}: {' '.join(cmd[3:])}", flush=True)
        entry = timing.setdefault(name, {"seconds": 0.0, "calls": 0})
        if entry.pop("running_since", None) is not None:  # the last call was killed: its time is lost
            entry["cut_off"] = entry.get("cut_off", 0) + 1
        entry["running_since"] = time.time()
        atomic_write_text(timing_path, json.dumps(timing, indent=2))
        t0 = time.perf_counter()
        proc = subprocess.run(cmd)
        del entry["running_since"]
        entry["seconds"] += time.perf_counter() - t0
        entry["calls"] += 1
        entry["complete"] = proc.returncode == 0
        atomic_write_text(timing_path, json.dumps(timing, indent=2))
        if proc.returncode != 0:
            raise SystemExit(f"{name}: dipp eval failed (exit {proc.returncode}); rerun to resume")
    print(f"\n{'run':<22}{'episodes':>9}{'wall s':>9}{'calls':>6}{'same as Table I':>17}"
          f"{'SR - Table I':>22}{'SPL - Table I':>22}")
    total = 0.0
    for name in names:
        run, reference = args.out / name, RUNS[name][2]
        a, b = load_run(run), load_run(reference)
        same, shared = same_episodes(run, reference)
        t = timing[name]
        total += t["seconds"]
        print(f"{name:<22}{len(a.episodes):>9}{t['seconds']:>9.0f}{t['calls']:>6}{f'{same} of {shared}':>17}"
              f"{fmt_diff(paired_difference(a, b, 'sr')):>22}{fmt_diff(paired_difference(a, b, 'spl')):>22}")
    print(f"all {len(names)}: {total:.0f} s ({total / 60:.1f} min) with --workers {args.workers}")
    cut = {name: timing[name]["cut_off"] for name in names if timing[name].get("cut_off")}
    if cut:
        print("not in the total, calls killed before they ended (their time is unknown): "
              + ", ".join(f"{name} {n}" for name, n in cut.items()))


if __name__ == "__main__":
    main()
