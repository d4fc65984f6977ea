"""The simulator's own main job: a generated house, a scripted exploration episode through it, a
top-down picture and a first-person video.

The script is privileged (it knows the house): it visits the rooms nearest-first along geodesic
shortest paths and looks around once in each. It shows the simulator, not an agent.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dipp.config import SensorConfig, SimConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import largest_component
from dipp.sim.env import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ObjectNavEnv
from dipp.sim.episodes import generate_episodes
from dipp.sim.world import World, world_from_scene


def greedy_action(world: World, dist: np.ndarray, pose: np.ndarray, turn: float, step: float) -> int:
    """The action that best descends a distance field: forward if the current heading's next
    position is the best of all reachable headings, else a turn towards the best heading."""
    spec = world.grids.spec

    def after_forward(yaw: float) -> float:
        p = pose[:2] + step * np.array([math.cos(yaw), math.sin(yaw)])
        rc = spec.world_to_cell(p)
        if not (spec.contains_cell(rc) and world.is_navigable(*p)):
            return math.inf
        return float(dist[rc[0], rc[1]])

    n = round(2 * math.pi / turn)
    values = [after_forward(pose[2] + k * turn) for k in range(n)]
    best = int(np.argmin(values))
    if best == 0 or values[best] >= values[0] - 1e-6 and math.isfinite(values[0]):
        return MOVE_FORWARD
    return TURN_LEFT if best <= n // 2 else TURN_RIGHT


def scripted_exploration(env: ObjectNavEnv, max_steps: int, look_around: bool = True):
    """Visit every room (nearest first), turn 360° in each; yields (obs, info) after each step."""
    world = env.world
    assert world.scene is not None
    cfg = env.cfg
    spec = world.grids.spec
    reach = largest_component(world.grids.navigable)
    targets = []
    for room in world.scene.rooms:
        c = room.shape.representative_point()
        rc = spec.world_to_cell((c.x, c.y))
        cells = np.argwhere(reach)
        targets.append(tuple(cells[np.argmin(((cells - rc) ** 2).sum(1))]))
    steps = 0
    while targets and steps < max_steps:
        here = spec.world_to_cell(env.pose[:2])
        src = np.zeros(spec.shape, bool)
        src[here[0], here[1]] = True
        d_here = geodesic_distance(reach, src, spec.resolution)
        targets.sort(key=lambda t: d_here[t])
        target = targets.pop(0)
        goal = np.zeros(spec.shape, bool)
        goal[target] = True
        dist = geodesic_distance(reach, goal, spec.resolution)
        stuck = 0
        while steps < max_steps:
            rc = spec.world_to_cell(env.pose[:2])
            if dist[rc[0], rc[1]] < 0.4 or stuck > 12:
                break
            a = greedy_action(world, dist, env.pose, cfg.turn_angle, cfg.task.forward_step)
            obs, _, _, _, info = env.step(a)
            stuck = stuck + 1 if info["collided"] or a != MOVE_FORWARD else 0
            steps += 1
            yield obs, info
        for _ in range(round(2 * math.pi / cfg.turn_angle) if look_around else 0):
            if steps >= max_steps:
                break
            obs, _, _, _, info = env.step(TURN_RIGHT)
            steps += 1
            yield obs, info
    if steps < env.cfg.task.max_steps:
        obs, _, _, _, info = env.step(STOP)
        yield obs, info


def frame_image(obs: dict, max_depth: float) -> np.ndarray:
    """RGB and depth side by side, as one uint8 picture."""
    d = np.clip(obs["depth"] / max_depth, 0, 1)
    depth_rgb = (np.stack([d, d, d], -1) * 255).astype(np.uint8)
    return np.concatenate([obs["rgb"], depth_rgb], axis=1)


def write_video(frames: list[np.ndarray], path: Path, fps: int = 10) -> Path:
    """MP4 when ffmpeg is at hand (imageio-ffmpeg ships it), else a GIF beside it."""
    import imageio.v2 as imageio

    try:
        with imageio.get_writer(path, fps=fps, macro_block_size=8) as w:
            for f in frames:
                w.append_data(f)
        return path
    except Exception:  # no ffmpeg backend: a GIF needs only Pillow
        gif = path.with_suffix(".gif")
        imageio.mimsave(gif, frames, duration=1 / fps)
        return gif


def run_demo(out: str | Path, seed: int = 0, max_steps: int = 200, config: SimConfig | None = None) -> list[str]:
    from dipp.sim.procgen import generate_house
    from dipp.sim.scene import save_scene
    from dipp.viz.scene_plot import plot_scene

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    scene = generate_house(seed)
    save_scene(scene, out / f"{scene.name}.json")
    # 320 x 240: a video a person can watch; the fast default (160 x 120) is for agents.
    config = config or replace(SimConfig(), sensor=replace(SensorConfig(), width=320, height=240))
    world = world_from_scene(scene, config)
    eps = generate_episodes(world, f"{scene.name}.json", 1, seed)
    if not eps:
        raise ValueError(f"{scene.name}: no goal reachable; try another --seed")
    ep = eps[0]
    env = ObjectNavEnv(world, config, seed=seed)
    obs, info = env.reset(options={"episode": ep})
    frames = [frame_image(obs, env.cfg.sensor.max_depth)]
    traj = [info["world_pose"][:2]]
    for obs, info in scripted_exploration(env, max_steps):
        frames.append(frame_image(obs, env.cfg.sensor.max_depth))
        traj.append(info["world_pose"][:2])
    png = plot_scene(scene, out / "topdown.png", episode=ep, zone=world.success_zone(ep.object_category),
                     zone_spec=world.grids.spec, trajectory=np.array(traj),
                     title=f"{scene.name}: scripted exploration, {info['steps']} steps "
                     f"(goal zone: {ep.object_category})")
    video = write_video(frames, out / "first_person.mp4")
    dt = time.perf_counter() - t0
    return [
        f"house {scene.name}: {len(scene.rooms)} rooms, {scene.area():.0f} m², {len(scene.objects)} objects",
        f"episode {ep.episode_id}: find {ep.object_category}, start {ep.geodesic_distance:.1f} m from it",
        f"scripted exploration: {info['steps']} steps, {info['path_length']:.1f} m walked, "
        f"{info['geodesic_distance']:.1f} m from the goal zone at the end",
        f"wrote {png} and {video} ({len(frames)} frames) in {dt:.1f} s",
    ]
