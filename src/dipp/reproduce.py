"""``dipp reproduce``: the whole paper pipeline on the embedded default, as a list of ``dipp``
commands run one after the other.

    dipp reproduce --preset cpu --out runs/repro [--per-category K] [--workers W] [--dry-run]

Steps: training houses -> training set -> Topo-Diff with the two-stage curriculum, the
"Only Stage 2" ablation and the regression twin -> with the ``cpu`` preset, each one's export whose
decisions read U_nav as the blend chosen on training pairs (``dipp model layout-fields``: the models
imagine the layout, as the shipped ones do) -> their ``dipp model quality`` figures ->
the sampler benchmark (Fig. 4) -> every agent on the shipped val-v2
benchmark (Gibson-sized houses, the detector model; Tables I-III and the Node Recall baselines) ->
``REPORT.md``. Every command resumes where
it stopped (scenes and shards that exist are kept, training continues from its last checkpoint,
evaluation skips finished episodes), and a step whose marker ``.done/<step>`` exists is skipped, so
rerunning the same command after a kill continues the run. ``--dry-run`` prints the commands.

The ``paper`` preset is the paper's recipe sized for GPUs: the paper's full epochs, the ``paper`` model
(no layout heads: the paper's losses alone, so no export step) and a larger training set; training goes
through ``accelerate launch`` with bf16.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from dipp.sim.valsets import shipped

DEFAULT_BENCHMARK = shipped("v2")


@dataclass(frozen=True)
class ReproducePreset:
    """Sizes of one reproduce run; the model and curriculum come from ``dipp train --preset``."""

    train_houses: int  # training houses (seed 0, the Gibson-matched generator; the benchmarks' use 1000 and 2000)
    samples: int  # training pairs (train + val splits of the training houses)
    epochs_scale: float  # both stages' epochs x this (1.0 = the paper's 200 + 150, Sec. V-C)
    sampling_pairs: int  # val pairs of the sampler benchmark
    distributed: bool  # train through accelerate launch with bf16
    model_preset: str  # dipp train --preset of Topo-Diff (both curricula)
    twin_preset: str  # dipp train --preset of the regression twin
    export_pairs: int = 0  # training pairs the layout export's blend is chosen on; 0: no layout, no export

    @classmethod
    def named(cls, name: str) -> ReproducePreset:
        if name == "cpu":
            # ~40 min of training per model on one core of a 2-core machine (10 + 8 epochs); the shipped
            # defaults' recipes, which imagine the layout
            return cls(train_houses=150, samples=8000, epochs_scale=0.05, sampling_pairs=10, distributed=False,
                       model_preset="cpu-layout", twin_preset="regress-layout-cpu", export_pairs=400)
        if name == "paper":
            return cls(train_houses=800, samples=100_000, epochs_scale=1.0, sampling_pairs=100, distributed=True,
                       model_preset="paper", twin_preset="regress-cpu")
        raise ValueError(f"unknown preset {name!r}; expected cpu or paper")


FUSION_ALPHAS = (0.0, 0.3, 0.5, 0.7)  # Table II's sweep (Sec. V-D-2a)


def plan(out: Path, preset: str = "cpu", per_category: int | None = None, workers: int = 2,
         benchmark: Path = DEFAULT_BENCHMARK) -> list[tuple[str, list[str]]]:
    """The (step name, argv) list of a reproduce run into ``out``."""
    p = ReproducePreset.named(preset)
    scenes, data = out / "scenes-train", out / "dataset"
    main_run, s2_run, twin_run = out / "run-stage1+2", out / "run-stage2-only", out / "run-regress"
    episodes = benchmark / "episodes.json.gz"
    ev = out / "eval"
    subset = [] if per_category is None else ["--per-category", str(per_category)]
    common = ["--episodes", str(episodes), "--workers", str(workers), *subset]

    def train(run: Path, *extra: str, model_preset: str = p.model_preset) -> list[str]:
        # a run is resumed once its folder exists (--resume refuses a run that is not there)
        resume = ["--resume"] if run.is_dir() else []
        args = ["--data", str(data), "--out", str(run), "--preset", model_preset, "--epochs-scale",
                str(p.epochs_scale), *resume, *extra]
        if p.distributed:
            return ["accelerate", "launch", "-m", "dipp.train", *args, "--mixed-precision", "bf16"]
        return ["dipp", "train", *args]

    steps: list[tuple[str, list[str]]] = [
        ("scenes", ["dipp", "scenes", "generate", "--out", str(scenes), "--count", str(p.train_houses), "--seed", "0"]),
        ("dataset", ["dipp", "dataset", "build", "--scenes", str(scenes), "--out", str(data), "--samples",
                     str(p.samples), "--workers", str(workers), "--seed", "0"]),
        ("train-stage1+2", train(main_run, "--stage", "both")),
        ("train-stage2-only", train(s2_run, "--stage", "2", "--init", "none")),
        # the regression twin on the same data and curriculum: the reference for the diffusion model
        ("train-regress", train(twin_run, "--stage", "both", model_preset=p.twin_preset)),
    ]
    if p.export_pairs:  # each run's export reads U_nav as the blend chosen on training pairs
        runs = {"stage1+2": main_run, "stage2-only": s2_run, "regress": twin_run}
        exports = {name: out / f"model-{name}" for name in runs}
        steps += [(f"export-{name}", ["dipp", "model", "layout-fields", "--checkpoint", str(run), "--data", str(data),
                                      "--split", "train", "--pairs", str(p.export_pairs), "--out",
                                      str(out / f"layout-fields-{name}.json"), "--export", str(exports[name]),
                                      "--weight", "auto", "--overwrite"])
                  for name, run in runs.items()]
        main_run, s2_run, twin_run = exports["stage1+2"], exports["stage2-only"], exports["regress"]
    steps += [(f"quality-{name}", ["dipp", "model", "quality", "--checkpoint", str(run), "--data", str(data),
                                   "--out", str(out / f"quality-{name}.json")])
              for name, run in (("stage1+2", main_run), ("regress", twin_run))]
    bench = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_sampling.py"
    if bench.is_file():  # a source checkout; a wheel install has no benchmarks/
        steps.append(("sampling", [sys.executable, str(bench), "--checkpoint", str(main_run), "--data", str(data),
                                   "--pairs", str(p.sampling_pairs), "--out", str(out / "sampling.json")]))
    steps += [
        ("eval-dipp-hier", ["dipp", "eval", "--agent", "dipp-hier", "--checkpoint", str(main_run), "--out",
                            str(ev / "dipp-hier"), *common]),
        *[(f"eval-dipp-fusion-a{a}", ["dipp", "eval", "--agent", "dipp-fusion", "--checkpoint", str(main_run),
                                      "--alpha", str(a), "--out", str(ev / f"dipp-fusion-a{a}"), *common])
          for a in FUSION_ALPHAS],
        ("eval-stage2-only", ["dipp", "eval", "--agent", "dipp-fusion", "--checkpoint", str(s2_run), "--alpha", "0.5",
                              "--out", str(ev / "dipp-fusion-a0.5-stage2-only"), *common]),
        ("eval-dipp-regress", ["dipp", "eval", "--agent", "dipp-regress", "--checkpoint", str(twin_run), "--out",
                               str(ev / "dipp-regress"), *common]),
        ("eval-fbe", ["dipp", "eval", "--agent", "fbe", "--out", str(ev / "fbe"), *common]),
        ("eval-oracle", ["dipp", "eval", "--agent", "oracle-potential", "--checkpoint", str(main_run), "--out",
                         str(ev / "oracle-potential"), *common]),
        *[(f"eval-{name}", ["dipp", "eval", "--agent", name, "--node-counts-from", str(ev / "dipp-hier"), "--out",
                            str(ev / name), *common]) for name in ("random-nodes", "frontier-nodes")],
    ]
    report = ["dipp", "report", *[str(ev / n) for n in (
        "dipp-hier", *[f"dipp-fusion-a{a}" for a in FUSION_ALPHAS], "dipp-fusion-a0.5-stage2-only", "dipp-regress",
        "fbe",
        "oracle-potential", "random-nodes", "frontier-nodes")], "--out", str(out / "REPORT.md"),
        "--overwrite"]  # the report is remade from the results whenever the pipeline reaches it
    if bench.is_file():
        report += ["--sampling", str(out / "sampling.json")]
    steps.append(("report", report))
    return steps


def reproduce(out: str | Path, preset: str = "cpu", per_category: int | None = None, workers: int = 2,
              dry_run: bool = False, echo=print) -> Path:
    """Run (or continue) every step of ``plan``; returns the report's path. Times go to
    ``out/timings.tsv`` (step, seconds of this call)."""
    out = Path(out)
    steps = plan(out, preset, per_category, workers)
    if dry_run:
        for name, argv in steps:
            echo(f"# {name}\n{shlex.join(argv)}")
        return out / "REPORT.md"
    markers = out / ".done"
    markers.mkdir(parents=True, exist_ok=True)
    for i, (name, argv) in enumerate(steps, 1):
        if (markers / name).exists():
            echo(f"[{i}/{len(steps)}] {name}: done earlier, skipped")
            continue
        echo(f"[{i}/{len(steps)}] {name}: {shlex.join(argv)}")
        t = time.time()
        r = subprocess.run(argv)
        if r.returncode != 0:
            raise RuntimeError(f"step {name} failed (exit {r.returncode}); fix it and rerun the same command "
                               "to continue from there")
        seconds = time.time() - t
        with open(out / "timings.tsv", "a") as f:
            f.write(f"{name}\t{seconds:.0f}\n")
        (markers / name).touch()
    return out / "REPORT.md"
