"""``dipp scenes tour``, the simulator's own main job: a generated house, a scripted exploration
episode through it (dipp.sim.scripted), a top-down picture and a first-person video.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from dipp.config import SensorConfig, SimConfig
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import generate_episodes
from dipp.sim.scripted import scripted_exploration
from dipp.sim.world import world_from_scene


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
