"""Sensor speed: frames/s of Sensor.render at 160x120 and 640x480 on one thread, over the example
scene, from random navigable poses; plus scene_mesh on a 12-room house and mesh_grids on a mesh of
~100k faces. Target: ~400 frames/s at 160x120.

    python benchmarks/bench_sensor.py [--frames N]
"""

from __future__ import annotations

import os

# One core: pin the process and keep every thread pool at one thread before numpy loads.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "TBB_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from dipp.config import SensorConfig  # noqa: E402
from dipp.sim.grid import scene_grids  # noqa: E402
from dipp.sim.mesh import SceneMesh, scene_mesh  # noqa: E402
from dipp.sim.mesh_import import mesh_grids  # noqa: E402
from dipp.sim.scene import load_scene, scene_from_dict  # noqa: E402
from dipp.sim.sensor import Sensor  # noqa: E402
from dipp.sim.synthetic import grid_house  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "src" / "dipp" / "assets" / "scenes" / "flat-2bed.json"


def one_thread(pin: bool) -> None:
    """Single-threaded numpy/torch; with ``pin`` also bind the process to one core (on a shared
    machine that core may be busy, so by default the scheduler picks a free one)."""
    if pin and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


def best_of(fn, repeats: int = 5) -> tuple[float, float]:
    """(best wall time, best CPU time of this process) of ``repeats`` calls after one warm-up. CPU time
    counts every thread, so CPU ~ wall shows the work is single-threaded, and CPU time is the
    one-core cost even when other jobs share the machine."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def rate(label: str, times: tuple[float, float], frames: int) -> str:
    wall, cpu = times[0] / frames, times[1] / frames
    return f"  {label:28s}: {1 / wall:7.1f} frames/s wall ({wall * 1e3:6.2f} ms), {1 / cpu:7.1f} frames/s CPU time"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000, help="frames per measurement at 160x120 (1/20 at 640x480)")
    ap.add_argument("--pin", action="store_true", help="bind the process to one core")
    args = ap.parse_args()
    one_thread(args.pin)
    scene = load_scene(EXAMPLE)
    mesh = scene_mesh(scene)
    grids = scene_grids(scene)
    rows, cols = np.nonzero(grids.navigable)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(rows), 256)
    xy = grids.spec.cell_to_world(np.stack([rows[pick], cols[pick]], axis=1))
    yaws = rng.uniform(-math.pi, math.pi, len(pick))
    print(f"example scene {scene.name}: {mesh.num_faces} faces, {len(pick)} random navigable poses, one thread"
          f" (CPU time = the one-core cost; wall time suffers when other jobs share the machine)")
    # Best of several short runs: on a shared machine the minimum is the least disturbed figure.
    for (w, h), frames in (((160, 120), args.frames), ((640, 480), max(10, args.frames // 20))):
        chunk = max(1, frames // 10)
        for noise in (False, True):
            sensor = Sensor(mesh, SensorConfig(width=w, height=h, seg_noise=noise))
            frame_rng = np.random.default_rng(1)
            start = iter(range(10**9))

            def run(sensor=sensor, chunk=chunk, frame_rng=frame_rng, start=start):
                k0 = next(start) * chunk
                for k in range(k0, k0 + chunk):
                    j = k % len(pick)
                    sensor.render(float(xy[j, 0]), float(xy[j, 1]), float(yaws[j]), rng=frame_rng)

            label = f"{w}x{h} render" + (" + seg noise" if noise else "")
            print(rate(label, best_of(run, repeats=10), chunk))
        sensor = Sensor(mesh, SensorConfig(width=w, height=h))
        times = best_of(lambda sensor=sensor, chunk=chunk: [
            sensor.cast(float(xy[j, 0]), float(xy[j, 1]), float(yaws[j])) for j in range(chunk)], repeats=10)
        print(rate(f"{w}x{h} ray cast only", times, chunk))

    house = scene_from_dict(grid_house(4, 3))
    wall, cpu = best_of(lambda: scene_mesh(house), repeats=10)
    print(f"scene_mesh, 12-room house ({scene_mesh(house).num_faces} faces): {wall * 1e3:.1f} ms wall, "
          f"{cpu * 1e3:.1f} ms CPU")

    import trimesh.remesh

    v, f, idx = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=0.2, return_index=True)
    fine = SceneMesh(v, f, mesh.face_instance[idx], mesh.face_category[idx], mesh.face_kind[idx])
    cats = [o.category for o in scene.objects]
    wall, cpu = best_of(lambda: mesh_grids(fine, cats, spec=grids.spec), repeats=3)
    got = mesh_grids(fine, cats, spec=grids.spec)
    iou = (got.navigable & grids.navigable).sum() / (got.navigable | grids.navigable).sum()
    print(f"mesh_grids, example scene subdivided to {fine.num_faces} faces: {wall:.2f} s wall, {cpu:.2f} s CPU "
          f"(navigable IoU vs scene_grids {iou:.3f})")
    wall, cpu = best_of(lambda: Sensor(fine, SensorConfig()), repeats=3)
    print(f"Sensor build (Embree BVH) on {fine.num_faces} faces: {wall * 1e3:.0f} ms wall, {cpu * 1e3:.0f} ms CPU")
    sensor = Sensor(fine, SensorConfig())
    times = best_of(lambda: [sensor.render(float(xy[j, 0]), float(xy[j, 1]), float(yaws[j])) for j in range(100)],
                    repeats=5)
    print(rate(f"160x120 render, {fine.num_faces} faces", times, 100))


if __name__ == "__main__":
    main()
