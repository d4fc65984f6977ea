"""``dipp eval --video K``: Fig. 5-style videos of the K worst episodes of a result folder.

The worst by SPL (a failure scores 0; ties broken by episode id, so the choice is reproducible),
each replayed in this process with the evaluation's seeds, agent and environment, one thread, so
the recording is the evaluated episode. Writes ``videos/<episode id>.mp4`` (``.gif`` without
imageio-ffmpeg) and ``videos/<episode id>.png`` (the summary picture) into the result folder,
and ``videos/index.md`` listing them with the episode's figures; a video already there is kept,
so a rerun only adds what is missing.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dipp.fileio import atomic_write_text

VIDEOS_DIR = "videos"


def worst_episodes(records: Sequence[dict[str, Any]], k: int) -> list[dict[str, Any]]:
    """The ``k`` records of lowest SPL (ties: by episode id)."""
    return sorted(records, key=lambda r: (float(r.get("spl") or 0.0), r["id"]))[:k]


def write_videos(job, worker, episodes: Sequence, records: Sequence[dict[str, Any]], out: Path, k: int,
                 echo: Callable[[str], None] = print) -> list[Path]:
    """Record the ``k`` worst episodes of ``records`` (see the module docstring); returns the videos.
    ``job`` and ``worker`` are the evaluation's (dipp.eval.runner); ``episodes`` its Episodes."""
    from dipp.eval.workers import episode_agent, episode_env, one_thread_here
    from dipp.viz.episode_plot import mp4_available, record_episode

    by_id = {e.episode_id: e for e in episodes}
    chosen = worst_episodes([r for r in records if r["id"] in by_id], k)
    folder = out / VIDEOS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    ext = ".mp4" if mp4_available() else ".gif"
    made: list[Path] = []
    rows = ["| episode | goal | success | SPL | steps | blocked forwards (longest run) | targets given up | video |",
            "|---|---|---|---:|---:|---:|---:|---|"]
    for rec in chosen:
        ep = by_id[rec["id"]]
        clip, picture = folder / f"{ep.episode_id}{ext}", folder / f"{ep.episode_id}.png"
        if not (clip.is_file() and picture.is_file()):
            part_clip, part_picture = clip.with_name(f".part-{clip.name}"), picture.with_name(f".part-{picture.name}")
            with one_thread_here(job):  # the evaluation's arithmetic: the replay is the evaluated episode
                agent = episode_agent(job, ep, worker)
                info, _ = record_episode(episode_env(job, worker.world(ep.scene_path), rgb=True), agent, ep,
                                         video=part_clip, summary=part_picture, every=2)
            os.replace(part_picture, picture)
            os.replace(part_clip, clip)  # last: a video there means both files are whole
            if (info["steps"], bool(info["success"])) != (rec["steps"], bool(rec["success"])):
                echo(f"note: the recorded replay of {ep.episode_id} differs from its evaluation "
                     f"({info['steps']} vs {rec['steps']} steps)")
            echo(f"wrote {clip}")
        made.append(clip)
        rows.append(f"| {ep.episode_id} | {ep.object_category} | {'yes' if rec['success'] else 'no'} | "
                    f"{float(rec.get('spl') or 0.0):.3f} | {rec['steps']} | {rec.get('blocked_forwards', '-')} "
                    f"({rec.get('longest_blocked_run', '-')}) | {rec.get('targets_given_up', '-')} | "
                    f"[{clip.name}]({clip.name}), [picture]({picture.name}) |")
    atomic_write_text(folder / "index.md", f"# The {len(chosen)} worst episodes by SPL\n\n" + "\n".join(rows) + "\n")
    return made
