"""Semantic mapper: speed and map quality.

Speed: map updates per second at 160x120 and 640x480 on one core (target >= 200/s at 160x120),
single and batched (4 environments per call), each pass into a fresh map (every view is new to it);
and at 160x120 a revisit (the scan again into the map that holds it).

Quality: the scripted scan (12 headings 30° apart at the centre of every room, see
dipp.eval.map_quality.scan_poses) on the example flat and on generated houses, against the
simulator's complete map: explored IoU, obstacle IoU with one cell of tolerance (and its precision,
recall and the wall recall), category recall of objects taller than 0.3 m in view, category
precision at two cells. Each scene is mapped with the true poses and with dead-reckoning drift of
TaskConfig's size (seeded). Then one ObjectNavEnv episode (a seeded exploring walk) is mapped from
the true pose and from the env's own noisy odometry.

    python benchmarks/bench_mapping.py [--houses N] [--full] [--pictures DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from dataclasses import replace

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, before numpy loads

import numpy as np  # noqa: E402

from dipp.bench import one_core  # noqa: E402
from dipp.config import SensorConfig, SimConfig, TaskConfig  # noqa: E402
from dipp.eval.map_quality import (  # noqa: E402
    drifted_poses,
    evaluate_map,
    house_mapper,
    map_scan,
    render_scan,
    scan_poses,
    scan_visibility,
)
from dipp.mapping import SemanticMapper  # noqa: E402
from dipp.sim.grid import scene_grids  # noqa: E402
from dipp.sim.scene import load_scene  # noqa: E402

EXAMPLE = os.path.join(os.path.dirname(__file__), "..", "src", "dipp", "assets", "scenes", "flat-2bed.json")


# ------------------------------------------------------------------------------------------ speed
def _passes(n: int, length: int) -> list[int]:
    """Split n updates into passes over a scan of ``length`` frames."""
    return [min(length, n - k) for k in range(0, n, length)]


def bench_speed(scene, n_updates: int) -> list[tuple[str, float]]:
    """Updates/s. Each pass maps the scan into a fresh map, so every update sees what its map lacks (as
    an exploring agent does, and what costs most: the pocket search runs only where an update adds
    obstacle cells); only the update calls are timed. The last row maps the scan again into the map
    that already holds it (a revisit)."""
    grids = scene_grids(scene)
    poses = scan_poses(scene, grids)
    rows = []
    for w, h in ((160, 120), (640, 480)):
        sensor = SensorConfig(width=w, height=h)
        frames = render_scan(scene, poses, sensor)
        n = n_updates if w == 160 else max(n_updates // 8, 20)
        rates = []
        for _ in range(3):
            spent = 0.0
            for m in _passes(n, len(poses)):
                mapper = house_mapper(scene, sensor)
                t = time.perf_counter()
                for i in range(m):
                    mapper.update(frames.depth[i], frames.semantic[i], frames.poses[i])
                spent += time.perf_counter() - t
            rates.append(n / spent)
        rows.append((f"updates/s at {w}x{h}, one env", statistics.median(rates)))
        b = 4
        spent, done = 0.0, 0
        for m in _passes(max(n // b, 5) * b, len(poses)):
            mapper = SemanticMapper(sensor, batch_size=b)
            for e in range(b):
                mapper.reset(tuple(poses[0, :2]), env=e)
            calls = max(m // b, 1)
            t = time.perf_counter()
            for k in range(calls):
                idx = [(k * b + e) % len(poses) for e in range(b)]
                mapper.update_batch(frames.depth[idx], frames.semantic[idx], frames.poses[idx])
            spent += time.perf_counter() - t
            done += calls * b
        rows.append((f"updates/s at {w}x{h}, batch of {b} (per env)", done / spent))
        if w == 160:
            mapper = house_mapper(scene, sensor)
            for i in range(len(poses)):
                mapper.update(frames.depth[i], frames.semantic[i], frames.poses[i])
            t = time.perf_counter()
            for k in range(n):
                i = k % len(poses)
                mapper.update(frames.depth[i], frames.semantic[i], frames.poses[i])
            rows.append((f"updates/s at {w}x{h}, one env, revisiting", n / (time.perf_counter() - t)))
    return rows


# ---------------------------------------------------------------------------------------- quality
FIGURES = ("explored_iou", "obstacle_iou", "obstacle_precision", "obstacle_recall", "wall_recall",
           "category_recall", "category_precision")
SHORT = ("explIoU", "obstIoU", "obstP", "obstR", "wallR", "catR", "catP")


def scan_quality(scene, seed: int) -> dict:
    grids = scene_grids(scene)
    poses = scan_poses(scene, grids)
    frames = render_scan(scene, poses)
    visible = scan_visibility(scene, frames)
    clean = evaluate_map(map_scan(scene, frames), grids, scene, visible)
    drift = drifted_poses(poses, np.random.default_rng(seed))
    noisy = evaluate_map(map_scan(scene, frames, drift), grids, scene, visible)
    err = np.hypot(*(drift[:, :2] - poses[:, :2]).T)
    return {"scene": scene.name, "rooms": len(scene.rooms), "stops": len(poses) // 12,
            "clean": clean.to_dict(), "drift": noisy.to_dict(), "drift_final_m": float(err[-1]),
            "drift_final_deg": float(np.degrees(abs(math.remainder(drift[-1, 2] - poses[-1, 2], 2 * math.pi))))}


def print_quality(rows: list[dict]) -> None:
    head = f"{'scene':<22}{'stops':>6}  " + " ".join(f"{s:>8}" for s in SHORT)
    for key, title in (("clean", "true poses"), ("drift", "odometry drift (TaskConfig per step, seeded)")):
        print(f"\nscan quality, {title}")
        print(head)
        for r in rows:
            print(f"{r['scene']:<22}{r['stops']:>6}  " + " ".join(f"{r[key][f]:>8.3f}" for f in FIGURES))
        houses = rows[1:] if len(rows) > 1 else rows
        for name, agg in (("mean (houses)", statistics.mean), ("min (houses)", min)):
            print(f"{name:<22}{'':>6}  " + " ".join(f"{agg(r[key][f] for r in houses):>8.3f}" for f in FIGURES))
    print("\ndrift at the end of each scan: " + ", ".join(
        f"{r['scene']} {r['drift_final_m']:.2f} m / {r['drift_final_deg']:.1f} deg" for r in rows))


# --------------------------------------------------------------------------------- env episode
def env_episode(scene, steps: int, seed: int, gif_path: str | None = None) -> dict:
    """One ObjectNavEnv episode with odometry noise on: a seeded exploring walk (forward, turn away
    after a collision, a full turn every 40 steps), mapped from the true and the noisy pose."""
    from dipp.sim.env import MOVE_FORWARD, TURN_LEFT, TURN_RIGHT, ObjectNavEnv
    from dipp.sim.episodes import generate_episodes
    from dipp.sim.world import world_from_scene

    cfg = replace(SimConfig(), task=replace(TaskConfig(), odometry_noise=True, max_steps=steps + 1))
    world = world_from_scene(scene, cfg)
    episode = generate_episodes(world, f"{scene.name}.json", 1, seed)[0]
    env = ObjectNavEnv(world, cfg, seed=seed)
    obs, info = env.reset(options={"episode": episode})
    true_map, noisy_map = house_mapper(scene), house_mapper(scene)
    visible = np.zeros(len(scene.objects), dtype=np.int64)
    rng = np.random.default_rng(seed)
    recorder = None
    if gif_path:
        from dipp.viz.map_plot import MapGifRecorder

        recorder = MapGifRecorder(scale=2, goal=episode.object_category)
    from dipp.eval.map_quality import in_band_pixel_counts

    plan: list[int] = []
    for t in range(steps):
        true_map.update(obs["depth"], obs["semantic"], info["world_pose"])
        noisy_map.update(obs["depth"], obs["semantic"], obs["pose"])
        visible += in_band_pixel_counts(obs["depth"], obs["instance"], len(scene.objects))
        if recorder is not None:
            recorder.add(noisy_map.map, obs["rgb"])
        if not plan:
            if t % 40 == 0:
                plan = [TURN_LEFT] * 12
            elif info["collided"]:
                plan = [int(rng.choice([TURN_LEFT, TURN_RIGHT]))] * int(rng.integers(2, 6))
            else:
                plan = [MOVE_FORWARD]
        obs, _, term, trunc, info = env.step(plan.pop(0))
        if term or trunc:
            break
    grids = world.grids
    out = {"steps": t + 1, "path_m": info["path_length"],
           "pose_error_m": float(np.hypot(*(obs["pose"][:2] - info["world_pose"][:2]))),
           "true": evaluate_map(true_map.map, grids, scene, visible).to_dict(),
           "noisy": evaluate_map(noisy_map.map, grids, scene, visible).to_dict()}
    if recorder is not None:
        recorder.save(gif_path, fps=8)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=6, help="generated houses (seeds 0..N-1)")
    ap.add_argument("--full", action="store_true", help="more updates for the speed figures")
    ap.add_argument("--pictures", help="directory for a map picture and an episode GIF")
    ap.add_argument("--json", help="write all figures to this file")
    args = ap.parse_args()
    one_core()
    from dipp.sim.procgen import generate_house

    example = load_scene(EXAMPLE)
    print("speed (one core)")
    speed = bench_speed(example, 4000 if args.full else 800)
    for label, value in speed:
        print(f"  {label:<45}{value:>9.0f}")
    print(f"  target: >= 200 updates/s at 160x120 -> {'met' if speed[0][1] >= 200 else 'NOT met'}")

    rows = [scan_quality(example, 0)]
    for seed in range(args.houses):
        rows.append(scan_quality(generate_house(seed), seed + 1))
    print_quality(rows)

    gif = None
    if args.pictures:
        os.makedirs(args.pictures, exist_ok=True)
        gif = os.path.join(args.pictures, "episode_map.gif")
    ep = env_episode(example, 300, 0, gif)
    print(f"\nObjectNavEnv episode on {example.name}, odometry noise on: {ep['steps']} steps, "
          f"{ep['path_m']:.1f} m, final pose error {ep['pose_error_m']:.2f} m")
    print(f"{'pose given':<22}        " + " ".join(f"{s:>8}" for s in SHORT))
    for key, label in (("true", "true (world_pose)"), ("noisy", "noisy (obs pose)")):
        print(f"{label:<22}        " + " ".join(f"{ep[key][f]:>8.3f}" for f in FIGURES))
    if args.pictures:
        from dipp.viz.map_plot import save_map_png

        grids = scene_grids(example)
        frames = render_scan(example, scan_poses(example, grids))
        png = save_map_png(map_scan(example, frames), os.path.join(args.pictures, "scan_map.png"))
        print(f"\npictures: {png}, {gif}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"speed": dict(speed), "scans": rows, "episode": ep}, f, indent=1)


if __name__ == "__main__":
    main()
