"""``dipp demo``: the main job on the embedded default.

The shipped cpu checkpoint drives DIPP's hierarchical agent through the bundled demo episodes (the
first episode of each goal in val-v1: six houses' worth of ObjectNav in two held-out houses), then
one episode is replayed while recording it for a Fig. 5-style picture and video. Writes into
``out``: ``eval/`` (the evaluation folder, resumable like any ``dipp eval``), ``REPORT.md`` (the
table and the picture), ``episode.png`` and ``episode.mp4``.
"""

from __future__ import annotations

import time
from pathlib import Path

from dipp.fileio import atomic_write_text


def pick_episode(records: list[dict]) -> str:
    """The episode to picture: the longest success (the most to see), else the longest episode."""
    wins = [r for r in records if r["success"]]
    pool = wins or records
    return max(pool, key=lambda r: (r["steps"], r["id"]))["id"]


def episode_table(records: list[dict], summary: dict) -> list[str]:
    """Markdown rows: one per episode, then the means with their 95% intervals."""
    rows = ["| episode | goal | success | SPL | DTS (m) | steps | nodes | Node Recall |",
            "|---|---|---|---:|---:|---:|---:|---:|"]
    for r in records:
        nr = "-" if r.get("node_recall") is None else f"{r['node_recall']:.2f}"
        rows.append(f"| {r['id']} | {r['category']} | {'yes' if r['success'] else 'no'} | {r['spl']:.3f} | "
                    f"{r['dts']:.2f} | {r['steps']} | {r.get('num_nodes') or 0} | {nr} |")

    def ci(key: str) -> str:
        v, c = summary.get(key), (summary.get("ci") or {}).get(key)
        if v is None:
            return "-"
        return f"{v:.3f}" + (f" [{c[0]:.2f}, {c[1]:.2f}]" if c else "")

    rows.append(f"| **mean of {summary['n']}** | | SR {ci('sr')} | {ci('spl')} | {ci('dts')} | | | "
                f"{ci('node_recall')} |")
    return rows


def evaluation_time(summary: dict, t_eval: float, workers: int) -> str:
    """What the evaluation's two durations count: the episodes' own time and this run's wall clock."""
    return (f"{summary['n']} episodes: {summary.get('seconds') or 0:.0f} s of episode time (each episode from "
            f"its start to its end, summed over {workers} worker(s)); this run's evaluation took {t_eval:.0f} s "
            "of wall clock, the input checks and worker start-up included")


def demo_time(total: float, t_eval: float) -> str:
    return (f"in {total:.0f} s of wall clock (the evaluation {t_eval:.0f} s, then the recorded replay with its "
            f"picture and video {total - t_eval:.0f} s)")


def run_demo(out: str | Path = "out/demo", checkpoint: str | Path | None = None, episodes: str | Path | None = None,
             workers: int = 2, video: bool = True, echo=print) -> Path:
    """Run the demo (see the module docstring); returns the report's path."""
    import torch
    from threadpoolctl import threadpool_limits

    from dipp.agents.registry import make_agent
    from dipp.eval.runner import evaluate, load_records
    from dipp.eval.workers import seed_episode
    from dipp.model.checkpoint import SHIPPED_CHECKPOINT
    from dipp.sim.env import ObjectNavEnv
    from dipp.sim.episodes import load_episodes
    from dipp.sim.valsets import SHIPPED
    from dipp.sim.world import load_world
    from dipp.viz.episode_plot import mp4_available, record_episode

    out = Path(out)
    checkpoint = Path(checkpoint) if checkpoint is not None else SHIPPED_CHECKPOINT
    if not (checkpoint / "config.json").is_file() and not checkpoint.is_dir():
        raise ValueError(f"{checkpoint}: no checkpoint (the shipped one lives in src/dipp/assets/checkpoints)")
    episodes = Path(episodes) if episodes is not None else SHIPPED / "demo.json.gz"
    t0 = time.time()
    echo(f"DIPP (hierarchical) with {checkpoint} on {episodes} ({workers} worker(s))")
    summary = evaluate("dipp-hier", episodes, out / "eval", checkpoint=checkpoint, workers=workers)
    demo_episodes = load_episodes(episodes, check_navigable=False)
    order = {e.episode_id: i for i, e in enumerate(demo_episodes)}
    records = sorted((r for r in load_records(out / "eval" / "episodes.jsonl") if r["id"] in order),
                     key=lambda r: order[r["id"]])  # file order, whichever worker finished first
    t_eval = time.time() - t0

    # one episode again, recorded: the evaluation's seeds and one thread, so it is the same episode
    chosen = pick_episode(records)
    ep = next(e for e in demo_episodes if e.episode_id == chosen)
    world = load_world(ep.scene_path)
    seed = int(summary["settings"].get("seed", 0))
    clip = out / ("episode.mp4" if mp4_available() else "episode.gif")
    with threadpool_limits(1):
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            seed_episode(seed, ep.episode_id)
            agent = make_agent("dipp-hier", world=world, checkpoint=checkpoint, seed=seed)
            info, _ = record_episode(ObjectNavEnv(world, seed=seed), agent, ep, video=clip if video else None,
                                     summary=out / "episode.png", every=2)
        finally:
            torch.set_num_threads(threads)
    evaluated = next(r for r in records if r["id"] == chosen)
    if (info["steps"], bool(info["success"])) != (evaluated["steps"], evaluated["success"]):
        echo(f"note: the recorded replay of {chosen} differs from its evaluation ({info['steps']} vs "
             f"{evaluated['steps']} steps)")

    lines = ["# dipp demo: DIPP (hierarchical) on the bundled demo episodes", "",
             f"Checkpoint `{summary['settings'].get('checkpoint')}`, episodes `{episodes}`. "
             f"{evaluation_time(summary, t_eval, workers)}.", "",
             *episode_table(records, summary), "",
             f"## Episode {chosen} (find {ep.object_category}): "
             f"{'success' if info['success'] else 'failure'} after {info['steps']} steps", "",
             "First-person view (top), the map with the trajectory (middle), the generated topological potential "
             "Û_topo in green with the graph's nodes in yellow (bottom); the legend names every mark.", "",
             "![episode](episode.png)", ""]
    if video:
        lines.append(f"Video: [{clip.name}]({clip.name})")
    report = out / "REPORT.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    for row in episode_table(records, summary):
        echo(row)
    echo(f"wrote {report}, {out / 'episode.png'}" + (f", {clip}" if video else "") + " " +
         demo_time(time.time() - t0, t_eval))
    return report
