"""The ``dipp`` command. Thin: it parses arguments and calls the stages' APIs.

Errors in user input (a bad scene or episode file, a wrong argument) end with a one-line message
and exit code 2; set DIPP_DEBUG=1 to see the traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from dipp.agents.registry import AGENT_NAMES
from dipp.validation import Interrupted, check_output_file, one_line, os_error_line, refuse_existing

# plain help (no Rich markup): a help string's brackets, as in pip install -e '.[ray]', print as
# written, and a flag shows no type label (it takes no value); the sub-commands inherit it
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="DIPP: diffusion-based potential planner for ObjectNav.")
scenes_app = typer.Typer(no_args_is_help=True, help="Generate, inspect and draw scenes.")
episodes_app = typer.Typer(no_args_is_help=True, help="Generate ObjectNav episodes.")
app.add_typer(scenes_app, name="scenes")
dataset_app = typer.Typer(no_args_is_help=True, help="Build and inspect the training set.")
app.add_typer(episodes_app, name="episodes")
app.add_typer(dataset_app, name="dataset")
model_app = typer.Typer(no_args_is_help=True, help="Inspect trained potential models.")
app.add_typer(model_app, name="model")
export_app = typer.Typer(no_args_is_help=True, help="Write episodes and scenes in other simulators' layouts.")
app.add_typer(export_app, name="export")


def main(argv: list[str] | None = None, prog: str = "dipp") -> None:
    """Entry point: run the app, turning user-input errors into one clear line
    (``error: FILE: FIELD: what is wrong`` for a bad input file, see dipp.validation)."""
    try:
        app(args=bare_ray(sys.argv[1:] if argv is None else list(argv)), prog_name=prog)
    except Interrupted as e:  # Ctrl-C: what was kept, not a traceback
        typer.secho(one_line(str(e)), err=True, fg="yellow")
        sys.exit(130)
    except (ValueError, OSError, KeyError) as e:
        if os.environ.get("DIPP_DEBUG"):
            raise
        if isinstance(e, OSError):
            msg = os_error_line(e)
        else:
            msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        typer.secho(f"error: {one_line(str(msg))}", err=True, fg="red")
        sys.exit(2)


RAY_LOCAL = "local"  # what a bare --ray stands for: a local Ray on this machine
RAY_HELP = ("run the tasks on Ray: a bare --ray (or --ray local) starts a local Ray on this machine, --ray auto "
            "or --ray ray://HOST:PORT joins a cluster (pip install -e '.[ray]'; README, Running on a cluster)")
RAY_FS_HELP = "with --ray: the workers read the checkpoint and scenes at these paths (a filesystem every node shares)"


def bare_ray(args: list[str]) -> list[str]:
    """``--ray`` with no address after it (last, or another option next) stands for a local Ray:
    the parser needs a value, so one is put in."""
    out: list[str] = []
    for i, a in enumerate(args):
        out.append(a)
        if a == "--ray" and (i + 1 == len(args) or args[i + 1].startswith("-")):
            out.append(RAY_LOCAL)
    return out


def ray_config(address: str | None, workers: int | None, shared_fs: bool):
    """The RayConfig of --ray [ADDRESS] (None without it); --workers, if given, is the number of actors."""
    if address is None:
        if shared_fs:
            raise ValueError("--ray-shared-fs goes with --ray")
        return None
    from dipp.config import RayConfig
    from dipp.distributed.ray_pool import import_ray

    import_ray()  # not installed: one line saying how, before anything runs
    return RayConfig(address=None if address == RAY_LOCAL else address, actors=workers, shared_fs=shared_fs,
                     num_cpus=workers if address == RAY_LOCAL else None)


# ------------------------------------------------------------------------------------------ scenes
@scenes_app.command("generate")
def scenes_generate(
    out: Annotated[Path, typer.Option(help="folder for the scene JSON files")],
    count: Annotated[int, typer.Option(min=1, help="number of houses")] = 10,
    seed: Annotated[int, typer.Option(help="seed; use different seeds for train and val")] = 0,
    preset: Annotated[str, typer.Option(help="house distribution: gibson (matched to Gibson's per-floor areas) "
                                             "v1 (val-v1's) or low-obstacles (gibson with more loops and low pieces "
                                             "the mapper cannot see)")] = "gibson",
) -> None:
    """Generate procedural houses as dipp-scene/1 JSON files (resumable: existing files are kept)."""
    from dipp.config import ProcgenConfig
    from dipp.sim.procgen import generate_scenes

    paths = generate_scenes(out, count, seed, ProcgenConfig.preset(preset))
    typer.echo(f"{len(paths)} scenes in {out}")


@scenes_app.command("show")
def scenes_show(
    scene: Annotated[Path, typer.Argument(help="a dipp-scene/1 JSON file")],
    out: Annotated[Path, typer.Option(help="PNG to write")],
    episodes: Annotated[Path | None,
                        typer.Option(help="episode file: draw an episode's start and success zone")] = None,
    episode_id: Annotated[str | None, typer.Option(help="which episode (default: the first in this scene)")] = None,
    nodes: Annotated[bool, typer.Option("--nodes", help="draw the ground-truth topological nodes and edges")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """Draw a scene from above: rooms, walls, doors, objects by category."""
    from dipp.sim.scene import load_scene
    from dipp.viz.scene_plot import plot_scene

    refuse_existing(out, overwrite)
    sc = load_scene(scene)
    kwargs: dict = {}
    if episodes is not None:
        from dipp.sim.episodes import load_episodes
        from dipp.sim.world import world_from_scene

        eps = [e for e in load_episodes(episodes, check_navigable=False) if Path(e.scene_path or "").name == scene.name]
        if episode_id is not None:
            eps = [e for e in eps if e.episode_id == episode_id]
        if not eps:
            raise ValueError(f"{episodes}: no episode {episode_id or ''} in scene {scene.name}")
        world = world_from_scene(sc)
        kwargs.update(episode=eps[0], zone=world.success_zone(eps[0].object_category), zone_spec=world.grids.spec,
                      title=f"{sc.name}: {eps[0].episode_id}, find {eps[0].object_category}")
    if nodes:
        from dipp.potentials import topo_nodes, traversable_space
        from dipp.sim.grid import scene_grids

        grids = scene_grids(sc)
        graph = topo_nodes(traversable_space(grids), grids.spec.resolution)
        kwargs.update(nodes=graph.world(grids.spec), edges=graph.edges,
                      edge_paths=[grids.spec.cell_to_world(p) for p in graph.paths])
    plot_scene(sc, out, **kwargs)
    typer.echo(f"wrote {out}")


@scenes_app.command("tour")
def scenes_tour(
    out: Annotated[Path, typer.Option(help="folder for the pictures and video")] = Path("out/tour"),
    seed: Annotated[int, typer.Option(help="seed of the house and the episode")] = 0,
    steps: Annotated[int, typer.Option(min=1, help="steps of the scripted exploration")] = 200,
) -> None:
    """The simulator alone: a generated house, a scripted (privileged) exploration episode, a
    top-down picture and a first-person video."""
    from dipp.viz.tour import run_demo

    for line in run_demo(out, seed=seed, max_steps=steps):
        typer.echo(line)


@scenes_app.command("stats")
def scenes_stats(folder: Annotated[Path, typer.Argument(help="folder of scene JSON files")]) -> None:
    """Print the distribution of rooms, areas and object instances over a folder of scenes."""
    from dipp.sim.stats import format_stats, scene_stats

    paths = sorted(folder.glob("*.json"))
    if not paths:
        raise ValueError(f"{folder}: no scene files (*.json)")
    typer.echo(format_stats(scene_stats(paths)))


@scenes_app.command("rates")
def scenes_rates(
    folder: Annotated[Path, typer.Argument(help="folder of scene JSON files (the training houses)")],
    out: Annotated[Path, typer.Option(help="rates file to write (JSON)")],
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """How often rooms of each type hold each goal category, over a folder of houses: the goal-in-room
    rates the oracle-rooms agent reads (the shipped ones: assets/room_rates.json, made from
    'dipp scenes generate --count 1000 --seed 0')."""
    import json

    from dipp.fileio import atomic_write_text
    from dipp.sim.rooms import room_rates_doc, room_type_rates
    from dipp.sim.scene import load_scene

    refuse_existing(out, overwrite)
    paths = sorted(folder.glob("*.json"))
    if not paths:
        raise ValueError(f"{folder}: no scene files (*.json)")
    rates = room_type_rates(load_scene(p) for p in paths)
    doc = room_rates_doc(rates, len(paths), f"{len(paths)} houses of {folder.name}")
    atomic_write_text(out, json.dumps(doc, indent=1) + "\n")
    typer.echo(f"wrote {out}: the goal-in-room rates of {len(paths)} houses")


# ---------------------------------------------------------------------------------------- episodes
@episodes_app.command("generate")
def episodes_generate(
    scenes: Annotated[Path, typer.Option(help="folder of scene JSON files")],
    out: Annotated[Path, typer.Option(help="episode file to write (.json.gz)")],
    per_scene: Annotated[int, typer.Option(min=1, help="episodes per scene")] = 10,
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """Draw ObjectNav episodes (goal present and reachable, 1-30 m geodesic, start outside the zone)."""
    from dipp.sim.episodes import generate_episode_file

    refuse_existing(out, overwrite)
    check_output_file(out)
    n = generate_episode_file(scenes, out, per_scene, seed)
    typer.echo(f"wrote {n} episodes to {out}")


@episodes_app.command("benchmark")
def episodes_benchmark(
    out: Annotated[Path, typer.Option(help="folder for scenes/, episodes.json.gz, demo.json.gz, benchmark.json")],
    houses: Annotated[int | None, typer.Option(min=1, help="held-out houses (default: BenchmarkConfig)")] = None,
    per_category: Annotated[int | None, typer.Option(min=1, help="episodes per goal category")] = None,
    seed: Annotated[int | None, typer.Option(help="house and episode seed (v1 1000, v2 2000; train uses 0)")] = None,
    version: Annotated[str, typer.Option(help="v1 or v2 (Gibson-sized houses, the detector model)")] = "v1",
) -> None:
    """Make the embedded val benchmark: held-out houses, episodes balanced over the six goals
    (the defaults of a version reproduce its shipped copy byte for byte)."""
    import dataclasses

    from dipp.config import BenchmarkConfig
    from dipp.sim.valsets import make_benchmark

    changes = {k: v for k, v in (("houses", houses), ("per_category", per_category), ("seed", seed)) if v is not None}
    cfg = BenchmarkConfig.version(version)
    if changes:
        cfg = dataclasses.replace(cfg, name=f"{cfg.name}-custom", **changes)
    m = make_benchmark(out, cfg)
    typer.echo(f"{m['name']}: {m['episodes']} episodes in {m['houses']} houses "
               f"({', '.join(f'{k} {v}' for k, v in m['by_category'].items())}) in {out}")


@episodes_app.command("import-habitat")
def episodes_import_habitat(
    episodes: Annotated[Path, typer.Option(help="Habitat ObjectNav-v1 episode file (.json.gz; with its content/ "
                                                "folder when there is one)")],
    scenes: Annotated[Path, typer.Option(help="folder the episodes' scene_ids are relative to (HM3D-style: "
                                              "<name>.glb, <name>.semantic.glb, <name>.semantic.txt)")],
    out: Annotated[Path, typer.Option(help="folder for episodes.json.gz and scenes/")],
    skip_invalid: Annotated[bool, typer.Option(
        "--skip-invalid", help="leave out episodes that cannot run here (start off the floor or not navigable, goal "
                               "unreachable, not one of the six goals) instead of refusing the file")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace OUT/episodes.json.gz if it exists")] = False,
) -> None:
    """Import Habitat ObjectNav episodes and HM3D-style scenes as a dipp episode file and scenes
    (docs/habitat.md)."""
    from dipp.sim.habitat_import import import_habitat

    refuse_existing(out / "episodes.json.gz", overwrite)
    check_output_file(out / "episodes.json.gz")
    r = import_habitat(episodes, scenes, out, skip_invalid=skip_invalid)
    typer.echo(f"wrote {r['episodes']} episodes in {r['scenes']} scenes to {r['file']}"
               + (f"; left out {len(r['skipped'])} that cannot run here" if r["skipped"] else ""))
    if r["demoted"]:
        typer.echo(f"note: {r['demoted']} instance(s) named like a goal but not among the file's goals were imported "
                   "as unlabelled structure (Habitat does not count them either)")


@export_app.command("habitat")
def export_habitat_command(
    episodes: Annotated[Path, typer.Option(help="dipp episode file (.json.gz) whose scenes are dipp-scene/1 files")],
    out: Annotated[Path, typer.Option(help="folder for objectnav/SPLIT/ (ObjectNav-v1 episodes) and scenes/ "
                                           "(y-up .glb stages with HM3D-style semantics)")],
    split: Annotated[str, typer.Option(help="split name of the episode files")] = "val",
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace an earlier export in OUT")] = False,
) -> None:
    """Export episodes and their scenes in Habitat's ObjectNav-v1 layout, y-up (docs/habitat.md)."""
    from dipp.sim.habitat import export_habitat

    top = out / "objectnav" / split / f"{split}.json.gz"
    refuse_existing(top, overwrite)
    check_output_file(top)
    r = export_habitat(episodes, out, split=split)
    typer.echo(f"wrote {r['episodes']} episodes, {r['goals']} goals with {r['view_points']} view points and "
               f"{r['scenes']} scenes under {out}; habitat-lab: data_path={r['file']}, scenes_dir={out}")
@episodes_app.command("lifelong")
def episodes_lifelong(
    scenes: Annotated[Path, typer.Option(help="folder of scene JSON files (a benchmark's scenes/: its map and "
                                              "detector settings too)")],
    out: Annotated[Path, typer.Option(help="lifelong file to write (.json.gz)")],
    per_scene: Annotated[int, typer.Option(min=1, help="sequences per scene")] = 3,
    goals: Annotated[str, typer.Option(help="goals per sequence, MIN..MAX (drawn evenly)")] = "5..10",
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """Draw lifelong sequences: a start and several goals in a row per house, each goal's distance from where
    the previous one is reached (docs/lifelong.md)."""
    from dipp.sim.lifelong import generate_lifelong_file

    lo, sep, hi = goals.partition("..")
    if not (sep and lo.strip().isdigit() and hi.strip().isdigit()):
        raise ValueError(f"--goals: expected MIN..MAX (e.g. 5..10), got {goals!r}")
    refuse_existing(out, overwrite)
    check_output_file(out)
    seqs = generate_lifelong_file(scenes, out, per_scene, int(lo), int(hi), seed)
    typer.echo(f"wrote {len(seqs)} sequences ({sum(len(s.goals) for s in seqs)} goals) to {out}")


# ----------------------------------------------------------------------------------------- dataset
@dataset_app.command("build")
def dataset_build(
    scenes: Annotated[Path, typer.Option(help="folder of scene files (train and val scenes are split from it)")],
    out: Annotated[Path, typer.Option(help="dataset folder: manifest.json, train/ and val/ shards")],
    samples: Annotated[int, typer.Option(min=1, help="number of training pairs, all splits together")],
    workers: Annotated[int | None, typer.Option(min=1, help="worker processes (default 1; with --ray: actors, "
                                                           "default one per CPU of the cluster)")] = None,
    shard: Annotated[str, typer.Option(help="this machine's slice I/N of the shards")] = "0/1",
    seed: Annotated[int, typer.Option(help="seed")] = 0,
    split: Annotated[str | None, typer.Option(help="build only this split's shards (train or val); a later call "
                                                   "without it builds the rest")] = None,
    ray: Annotated[str | None, typer.Option("--ray", metavar="[ADDRESS]", help=RAY_HELP)] = None,
    ray_shared_fs: Annotated[bool, typer.Option("--ray-shared-fs", help=RAY_FS_HELP)] = False,
) -> None:
    """Build (or resume) the training set: partial maps along exploration trajectories, targets
    [U_topo, U_nav] from the complete map."""
    from dipp.data.build import build_dataset, build_summary

    result = build_dataset(scenes, out, samples, workers=workers or 1, shard=shard, seed=seed, split=split,
                           ray=ray_config(ray, workers, ray_shared_fs))
    for line in build_summary(result):
        typer.echo(line)


@dataset_app.command("show")
def dataset_show(
    folder: Annotated[Path, typer.Argument(help="dataset folder")],
    out: Annotated[Path, typer.Option(help="PNG to write")],
    n: Annotated[int, typer.Option(min=1, help="pairs to show")] = 6,
    split: Annotated[str, typer.Option(help="train or val")] = "train",
    seed: Annotated[int, typer.Option(help="which pairs")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """A grid of pairs: partial map, U_topo with the nodes, U_nav for the goal."""
    from dipp.viz.dataset_plot import show_dataset

    refuse_existing(out, overwrite)
    typer.echo(f"wrote {show_dataset(folder, out, n=n, split=split, seed=seed)}")


# ------------------------------------------------------------------------------------------ model
@app.command()
def train(
    data: Annotated[str, typer.Option(help="dataset folder (dipp dataset build), or synthetic:N")],
    out: Annotated[Path, typer.Option(help="run folder: checkpoints, TensorBoard logs")],
    preset: Annotated[str, typer.Option(help="cpu (the CPU recipe), cpu-paper (the paper's layout at CPU size), "
                                             "paper (GPUs), cpu-layout (the CPU recipe that also imagines the layout), "
                                             "regress-cpu (the regression twin), regress-layout-cpu (the twin that "
                                             "also imagines the layout) or cpu-concat")] = "cpu",
    stage: Annotated[str, typer.Option(help="1, 2 or both (the two-stage curriculum)")] = "both",
    resume: Annotated[bool, typer.Option("--resume", help="continue from the run's last checkpoint")] = False,
    init: Annotated[str, typer.Option(help="Stage-2-only start: auto (Stage-1 weights of this run), none "
                                           "(Table III's 'Only Stage 2'), or a checkpoint path")] = "auto",
    epochs_scale: Annotated[float, typer.Option(help="multiply both stages' epochs (the paper: 200 + 150)")] = 1.0,
    val: Annotated[str | None, typer.Option(help="validation dataset folder")] = None,
    max_steps: Annotated[int | None, typer.Option(help="stop after this many optimiser steps of this call "
                                                       "(with --resume: this many more)")] = None,
    max_minutes: Annotated[float | None, typer.Option(help="stop after training this long (wall clock; resume "
                                                          "with --resume)")] = None,
    mixed_precision: Annotated[str | None, typer.Option(help="no, fp16 or bf16 (GPUs)")] = None,
    batch_size: Annotated[int | None, typer.Option(min=1, help="per-process batch (default: the preset's)")] = None,
    seed: Annotated[int | None, typer.Option(help="training seed (default: the preset's)")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="SECTION.FIELD=VALUE: change one field of the "
                                                                 "preset's model / diffusion / train config")] = None,
) -> None:
    """Train Topo-Diff with the two-stage curriculum (`python -m dipp.train` is this command, for `torchrun` and
    `accelerate launch`)."""
    from dipp.train import TrainingDiverged, train_command

    if stage not in ("1", "2", "both"):
        raise ValueError(f"--stage must be 1, 2 or both, not {stage!r}")
    try:
        result = train_command(data, str(out), preset=preset, stage=stage, resume=resume, init=init,
                               epochs_scale=epochs_scale, val=val, max_steps=max_steps,
                               mixed_precision=mixed_precision, batch_size=batch_size, seed=seed, settings=set_ or (),
                               max_minutes=max_minutes)
    except TrainingDiverged as e:  # one clear line, as for bad input
        raise ValueError(str(e)) from e
    if os.environ.get("RANK", "0") == "0":  # one line, not one per process
        state = "finished" if result.completed else "stopped early (resume with --resume)"
        typer.echo(f"{state}: stage {result.stage}, step {result.step}, last checkpoint {result.checkpoint}")


@model_app.command("quality")
def model_quality_command(
    checkpoint: Annotated[Path, typer.Option(help="checkpoint or run folder (diffusion or regression)")],
    data: Annotated[Path, typer.Option(help="dataset folder (dipp dataset build)")],
    pairs: Annotated[int, typer.Option(min=1, help="pairs, spread evenly over the split")] = 200,
    split: Annotated[str, typer.Option(help="val (houses the model never saw) or train (how well it fits the "
                                            "pairs it learned from)")] = "val",
    sampler: Annotated[str | None, typer.Option(help="ddpm, ddim or dpm++ (default: the checkpoint's decision "
                                                     "sampler)")] = None,
    steps: Annotated[int | None, typer.Option(min=1, help="sampler steps (default: the checkpoint's)")] = None,
    guidance: Annotated[float | None, typer.Option(help="classifier-free guidance scale w (default: the "
                                                        "checkpoint's; 1 = the conditional branch alone)")] = None,
    samples: Annotated[int | None, typer.Option(min=1, help="samples averaged per decision "
                                                            "(default: the model's)")] = None,
    seed: Annotated[int, typer.Option(help="sampling seed")] = 0,
    threads: Annotated[int, typer.Option(min=1, help="torch threads (the timing is per decision)")] = 1,
    out: Annotated[Path | None, typer.Option(help="JSON file for the figures")] = None,
    scenes: Annotated[Path | None, typer.Option(help="the scene folder the dataset was built from: adds, off the "
                                                     "map, references handed the unseen rooms (their types, or "
                                                     "which holds the goal)")] = None,
) -> None:
    """The model's fields against their targets on a dataset's val (or train) pairs, split by whether the goal
    is on the map, beside chance and a hand rule on the same pairs."""
    import json

    from dipp.eval.model_quality import model_quality, quality_lines

    if out is not None:
        check_output_file(out)
    res = model_quality(checkpoint, data, pairs=pairs, split=split, sampler=sampler, steps=steps,
                        guidance="checkpoint" if guidance is None else guidance, samples=samples, seed=seed,
                        threads=threads, out=out, scenes=scenes)
    for line in quality_lines(res):
        typer.echo(line)
    if out is None:
        typer.echo(json.dumps(res, indent=1))
    else:
        typer.echo(f"wrote {out}")


@model_app.command("layout-fields")
def model_layout_fields_command(
    checkpoint: Annotated[Path, typer.Option(help="checkpoint or run folder of a model with layout heads")],
    data: Annotated[Path, typer.Option(help="dataset folder (dipp dataset build)")],
    pairs: Annotated[int, typer.Option(min=1, help="pairs, spread evenly over the split")] = 400,
    split: Annotated[str, typer.Option(help="train (to choose on) or val (houses the model never saw)")] = "val",
    out: Annotated[Path | None, typer.Option(help="JSON file for the figures")] = None,
    export: Annotated[Path | None, typer.Option(help="write an inference export whose decisions read U_nav as "
                                                     "the blend of --weight")] = None,
    weight: Annotated[str | None, typer.Option(help="the export's blend weight in [0, 1], or auto (chosen on "
                                                    "--split train)")] = None,
    card: Annotated[Path | None, typer.Option(help="a MODEL_CARD.md for the export")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace an export folder that exists")] = False,
) -> None:
    """Which U_nav a model that imagines the layout reads best (its goal head, every-goal head, room
    probabilities times the goal-in-room rates, their blends), and its export that reads the chosen one."""
    import json

    from tqdm.auto import tqdm

    from dipp.eval.layout_fields import ROC_SLACK, choose_weight, export_blend, field_lines, layout_fields
    from dipp.fileio import atomic_write_text

    if (export is None) != (weight is None):
        raise ValueError("--export and --weight go together")
    if weight == "auto" and split != "train":
        raise ValueError("--weight auto chooses on training pairs: give --split train")
    if weight not in (None, "auto"):
        try:
            value = float(weight)
        except ValueError:
            raise ValueError(f"--weight must be a number in [0, 1] or auto, not {weight!r}") from None
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"--weight must be in [0, 1], got {weight}")
    if export is not None:
        refuse_existing(export, overwrite)
    if out is not None:
        check_output_file(out)
    text = None if card is None else card.read_text()
    bar = tqdm(total=pairs, desc="pairs", dynamic_ncols=True)
    try:
        res = layout_fields(checkpoint, data, pairs=pairs, split=split, progress=lambda k, n: bar.update(1))
    finally:
        bar.close()
    for line in field_lines(res):
        typer.echo(line)
    if out is not None:
        atomic_write_text(out, json.dumps(res, indent=1) + "\n")
        typer.echo(f"wrote {out}")
    if export is not None:
        chosen = choose_weight(res["candidates"]) if weight == "auto" else float(weight)
        if weight == "auto":
            typer.echo(f"--weight auto: blend {chosen:g} (the most off-map hits within {ROC_SLACK:g} of the best "
                       "off-map ROC)")
        export_blend(checkpoint, export, chosen, res["rates"], text)
        typer.echo(f"wrote {export}: U_nav read as the blend {chosen:g}")


# ------------------------------------------------------------------------------------------ report
@app.command()
def report(
    dirs: Annotated[list[Path], typer.Argument(help="evaluation folders (summary.json or episodes.jsonl)")],
    sampling: Annotated[Path | None,
                        typer.Option(help="sampling benchmark JSON (benchmarks/bench_sampling.py --out)")] = None,
    quality: Annotated[list[Path] | None, typer.Option(help="'dipp model quality --out' JSON (repeatable): a table "
                                                            "beside chance and the hand rule, and targets")] = None,
    out: Annotated[Path | None, typer.Option(help="markdown file to write")] = None,
    figures: Annotated[Path | None, typer.Option(help="folder for the figures (default: --out's folder)")] = None,
    seed: Annotated[int, typer.Option(help="bootstrap seed (recomputed CIs, paired differences)")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace --out if it exists")] = False,
) -> None:
    """Markdown tables like the paper's Tables I-III, our numbers beside the paper's, and the claims checked."""
    from dipp.eval.report import build_report
    from dipp.fileio import atomic_write_text

    if out is not None:
        refuse_existing(out, overwrite)
    figure_dir = figures if figures is not None else (out.parent if out is not None else None)
    text = build_report(dirs, sampling=sampling, figure_dir=figure_dir,
                        report_dir=out.parent if out is not None else None, seed=seed, quality=quality or ())
    typer.echo(text)
    if out is not None:
        atomic_write_text(out, text)
        typer.echo(f"wrote {out}", err=True)


# ---- eval --------------------------------------------------------------------------------------
@app.command("eval")
def eval_command(
    agent: Annotated[str, typer.Option(help=", ".join(AGENT_NAMES))],
    episodes: Annotated[Path, typer.Option(help="episode file (.json.gz)")],
    out: Annotated[Path, typer.Option(help="result folder: config.json, episodes.jsonl, summary.json; a rerun "
                                           "with the same settings resumes")],
    checkpoint: Annotated[Path | None, typer.Option(
        help="checkpoint or run folder, diffusion or regression (DIPP and oracle agents; default: the shipped "
             "cpu-layout one, or the shipped layout twin for dipp-regress)")] = None,
    sampler: Annotated[str | None, typer.Option(help="DIPP: ddpm, ddim or dpm++")] = None,
    steps: Annotated[int | None, typer.Option(min=1, help="DIPP: sampler steps per decision")] = None,
    guidance: Annotated[float | None, typer.Option(help="DIPP: classifier-free guidance scale")] = None,
    samples: Annotated[int | None, typer.Option(min=1, help="DIPP: samples averaged per decision")] = None,
    alpha: Annotated[float | None, typer.Option(min=0.0, max=1.0, help="dipp-fusion: weight of U_topo")] = None,
    mode: Annotated[str | None, typer.Option(help="oracle-potential, oracle-rooms: the planner, hier or fusion")
                    ] = None,
    paper_planner: Annotated[bool, typer.Option(
        "--paper-planner", help="DIPP and oracle agents: the paper's planner (next node on the graph path, goal "
                                "estimate always the argmax of U_nav), no shortcuts, frontier fallback nor "
                                "verified estimates")] = False,
    workers: Annotated[int | None, typer.Option(
        min=1, help="worker processes, one thread each (default 1; with --ray: actors, default one per CPU of the "
                    "cluster)")] = None,
    limit: Annotated[int | None, typer.Option(min=1, help="only the first N episodes of the file")] = None,
    per_category: Annotated[int | None, typer.Option(
        min=1, help="only the first K episodes of each goal category (a balanced subset)")] = None,
    num_nodes: Annotated[int | None, typer.Option(min=0, help="node baselines: K nodes in every episode")] = None,
    node_counts_from: Annotated[Path | None, typer.Option(help="node baselines: per-episode K from a DIPP eval "
                                                               "folder")] = None,
    max_steps: Annotated[int | None, typer.Option(min=1, help="episode step limit (default: the task's 500)")] = None,
    seed: Annotated[int, typer.Option(help="seed of every episode (with its id) and of the bootstrap")] = 0,
    skip_invalid: Annotated[bool, typer.Option(
        "--skip-invalid", help="leave out episodes that cannot run (bad start or goal, broken scene), counted in "
                               "the summary; without it they are refused before any episode runs")] = False,
    benchmark_noise: Annotated[bool, typer.Option(
        help="apply the detector model and odometry noise the episode file records (val-v2 does)")] = True,
    ray: Annotated[str | None, typer.Option("--ray", metavar="[ADDRESS]", help=RAY_HELP)] = None,
    ray_shared_fs: Annotated[bool, typer.Option("--ray-shared-fs", help=RAY_FS_HELP)] = False,
    video: Annotated[int, typer.Option(
        min=0, metavar="K", help="then videos (Fig. 5 style) of the K worst episodes by SPL, in the result folder's "
                                 "videos/")] = 0,
    lifelong: Annotated[bool, typer.Option(
        "--lifelong", help="--episodes is a lifelong file (dipp episodes lifelong): several goals per house without "
                           "reset, per-subtask and per-sequence results (docs/lifelong.md)")] = False,
    memory: Annotated[str, typer.Option(
        help="with --lifelong: what the agent keeps between goals: all (a), map (b: the graph rebuilt per goal) or "
             "none (c: reset per goal)")] = "all",
) -> None:
    """Run an agent on an episode file: per-episode results and SR / SPL / DTS / Node Recall with 95% CIs.
    One run writes into a folder at a time (a second is refused)."""
    from dipp.eval.runner import evaluate

    if num_nodes is not None and node_counts_from is not None:
        raise ValueError("give one of --num-nodes and --node-counts-from, not both")
    if mode is not None and agent not in ("oracle-potential", "oracle-rooms"):
        raise ValueError(f"--mode is for the oracles (dipp-hier and dipp-fusion name their mode), not {agent}")
    given = {"sampler": sampler, "steps": steps, "guidance": guidance, "samples": samples, "alpha": alpha,
             "mode": mode, "num_nodes": num_nodes,
             **({"shortcut": False, "frontier_fallback": False, "verify_estimates": False} if paper_planner else {}),
             "node_counts_from": None if node_counts_from is None else str(node_counts_from)}
    if lifelong or memory != "all":
        return _eval_lifelong(agent, episodes, out, checkpoint, {k: v for k, v in given.items() if v is not None},
                              memory, workers, limit, seed, max_steps, skip_invalid, benchmark_noise,
                              ray_config(ray, workers, ray_shared_fs), per_category, video, lifelong)
    s = evaluate(agent, episodes, out, checkpoint=checkpoint, options={k: v for k, v in given.items() if v is not None},
                 workers=workers or 1, limit=limit, seed=seed, max_steps=max_steps, per_category=per_category,
                 skip_invalid=skip_invalid, benchmark_noise=benchmark_noise,
                 ray=ray_config(ray, workers, ray_shared_fs), videos=video)

    def fmt(key: str) -> str:
        ci = s["ci"].get(key)
        return "-" if s[key] is None else f"{s[key]:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")

    typer.echo(f"{agent}: SR {fmt('sr')}  SPL {fmt('spl')}  DTS {fmt('dts')}  Node Recall {fmt('node_recall')}")
    b = s["settings"]
    typer.echo(f"perception: {b.get('perception') or 'ground truth'}, pose: "
               f"{'odometry noise' if b.get('odometry_noise') else 'exact'}")
    state = "complete" if s["complete"] else f"{s['n']} of {s['total']} episodes done"
    skipped = f", {s['n_invalid']} left out as invalid" if s.get("n_invalid") else ""
    typer.echo(f"{s['n']} episodes, {s['n_errors']} with errors{skipped} ({state}); results in {out}")


def _eval_lifelong(agent, episodes, out, checkpoint, options, memory, workers, limit, seed, max_steps, skip_invalid,
                   benchmark_noise, ray, per_category, video, lifelong) -> None:
    """``dipp eval --lifelong``: the sequences of a lifelong file, one line of results per view."""
    from dipp.eval.lifelong import evaluate_lifelong

    if not lifelong:
        raise ValueError("--memory goes with --lifelong")
    if per_category is not None or video:
        raise ValueError("--per-category and --video are for ordinary episodes, not --lifelong")
    s = evaluate_lifelong(agent, episodes, out, memory=memory, checkpoint=checkpoint, options=options,
                          workers=workers or 1, limit=limit, seed=seed, max_steps=max_steps, skip_invalid=skip_invalid,
                          benchmark_noise=benchmark_noise, ray=ray)

    def fmt(value, ci) -> str:
        return "-" if value is None else f"{value:.3f}" + (f" [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else "")

    c, q = s["ci"], s["sequences"]
    typer.echo(f"{agent} ({memory}): subtasks SR {fmt(s['sr'], c['sr'])}  SPL {fmt(s['spl'], c['spl'])}  "
               f"DTS {fmt(s['dts'], c['dts'])}")
    typer.echo(f"after the first goal: SR {fmt(s['later']['sr'], c['later_sr'])}  "
               f"SPL {fmt(s['later']['spl'], c['later_spl'])}")
    typer.echo(f"per sequence: {fmt(q['subtasks_completed'], None)} subtasks completed, path "
               f"{fmt(q['length_ratio'], None)} x the shortest through the goals")
    state = "complete" if s["complete"] else f"{s['n']} of {s['total']} sequences done"
    typer.echo(f"{s['n']} sequences, {s['n_subtasks']} subtasks, {s['n_errors']} with errors ({state}); "
               f"results in {out}")


# ------------------------------------------------------------------------------------ main jobs
@app.command()
def demo(
    out: Annotated[Path, typer.Option(help="folder for the report, the picture and the video")] = Path("out/demo"),
    checkpoint: Annotated[Path | None, typer.Option(
        help="Topo-Diff checkpoint (default: the shipped cpu-layout one)")] = None,
    episodes: Annotated[Path | None, typer.Option(help="episode file (default: the bundled demo set)")] = None,
    workers: Annotated[int, typer.Option(min=1, help="worker processes")] = 2,
    video: Annotated[bool, typer.Option(help="also write the episode's video")] = True,
) -> None:
    """The main job: DIPP's hierarchical agent with the shipped checkpoint on the bundled demo
    episodes; prints the table, writes REPORT.md with a Fig. 5-style picture of one episode."""
    from dipp.eval.demo import run_demo

    run_demo(out, checkpoint, episodes, workers, video, echo=typer.echo)


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option(help="folder for everything the run makes")] = Path("runs/reproduce"),
    preset: Annotated[str, typer.Option(help="cpu (this 2-core machine) or paper (GPUs)")] = "cpu",
    per_category: Annotated[int | None, typer.Option(
        min=1, help="evaluate the first K episodes of each goal (default: all 360 of val-v2)")] = None,
    workers: Annotated[int, typer.Option(min=1, help="processes for the dataset and the evaluations")] = 2,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="print the commands only")] = False,
) -> None:
    """Scenes, training set, both curricula, every agent on val-v2 and the report; rerun to continue."""
    from dipp.reproduce import reproduce as run

    report = run(out, preset, per_category, workers, dry_run, echo=typer.echo)
    if not dry_run:
        typer.echo(f"report: {report}")


@app.command()
def bench(
    stage: Annotated[list[str] | None, typer.Option(help="only these stages (sim, mapping, ...)")] = None,
) -> None:
    """Print the speed figures of each stage: the scripts under benchmarks/ in their quick settings."""
    from dipp.bench import run_all

    for line in run_all(stage):
        typer.echo(line)


if __name__ == "__main__":
    main()
