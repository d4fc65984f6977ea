"""A very large valid scene: how long ``load_scene`` (parsing and every check of the format, the
pair tests through a spatial index) and ``dipp scenes show`` (load and draw) take on one core.
Target: a 50 MB scene of 450,000 objects loads and draws in under 30 s.

    python benchmarks/bench_big_scene.py [--objects 450000] [--out DIR]

The house is a 3 x 3 grid of square rooms, doors between neighbours, 80 m across; the objects are
small boxes on a regular lattice inside the rooms, clear of the walls and of each other, one in
ten standing on the box below it (a stacked pair), with categories drawn from a seeded generator.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dipp.bench import one_core
from dipp.categories import CATEGORIES, OBSTACLE_KINDS
from dipp.sim.scene import FORMAT, load_scene

ROOM = 26.0  # metres per room side (3 x 3 rooms: 78 m across, inside MAX_EXTENT_M)


def big_scene(objects: int, seed: int = 0) -> dict:
    """A valid dipp-scene/1 document with ``objects`` objects (see the module docstring)."""
    rng = np.random.default_rng(seed)
    rooms, doors = [], []
    for i in range(3):
        for j in range(3):
            x0, y0 = i * ROOM, j * ROOM
            rooms.append({"id": f"r{i}{j}", "type": "living_room",
                          "polygon": [[x0, y0], [x0 + ROOM, y0], [x0 + ROOM, y0 + ROOM], [x0, y0 + ROOM]]})
            if i < 2:
                doors.append({"rooms": [f"r{i}{j}", f"r{i + 1}{j}"], "center": [x0 + ROOM, y0 + ROOM / 2],
                              "width": 1.0})
            if j < 2:
                doors.append({"rooms": [f"r{i}{j}", f"r{i}{j + 1}"], "center": [x0 + ROOM / 2, y0 + ROOM],
                              "width": 1.0})
    # lattice sites per room, 0.4 m clear of the walls; a tenth of the objects stand on another
    margin, base = 0.4, objects - objects // 10
    per_room = -(-base // 9)
    side = int(np.ceil(np.sqrt(per_room)))
    pitch = (ROOM - 2 * margin) / side
    size = 0.6 * pitch
    names = list(CATEGORIES + OBSTACLE_KINDS)
    out: list[dict] = []
    for k in range(base):
        room, site = divmod(k, per_room)
        i, j = divmod(room, 3)
        a, b = divmod(site, side)
        cx = i * ROOM + margin + (a + 0.5) * pitch
        cy = j * ROOM + margin + (b + 0.5) * pitch
        out.append({"category": names[int(rng.integers(len(names)))], "center": [round(cx, 4), round(cy, 4)],
                    "size": [round(size, 4), round(size, 4), 0.5], "yaw": 0.0, "elevation": 0.0})
    for k in range(objects - base):  # stacked on every ninth standing box
        below = out[(9 * k) % base]
        out.append({"category": "cup", "center": below["center"], "size": [round(size / 2, 4)] * 2 + [0.1],
                    "yaw": 0.0, "elevation": 0.5})
    return {"format": FORMAT, "name": f"big-{objects}", "wall_height": 2.5, "wall_thickness": 0.1,
            "rooms": rooms, "doors": doors, "objects": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--objects", type=int, default=450_000, help="objects in the house (default 450000)")
    ap.add_argument("--out", type=Path, default=None, help="folder for the scene and its picture (default: a "
                    "temporary one)")
    args = ap.parse_args()
    one_core()
    folder = args.out or Path(tempfile.mkdtemp(prefix="dipp-big-scene-"))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"big-{args.objects}.json"
    path.write_text(json.dumps(big_scene(args.objects)))
    mb = path.stat().st_size / 1e6
    t = time.perf_counter()
    cpu = time.process_time()
    scene = load_scene(path)
    load_s, load_cpu = time.perf_counter() - t, time.process_time() - cpu
    png = folder / f"big-{args.objects}.png"
    png.unlink(missing_ok=True)
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t = time.perf_counter()
    child0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    r = subprocess.run([sys.executable, "-m", "dipp.cli", "scenes", "show", str(path), "--out", str(png)],
                       env={**os.environ, **env}, capture_output=True, text=True)
    show_s = time.perf_counter() - t
    child1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    show_cpu = (child1.ru_utime + child1.ru_stime) - (child0.ru_utime + child0.ru_stime)
    if r.returncode != 0:
        raise SystemExit(f"dipp scenes show failed: {r.stderr.strip()}")
    print(f"scene {path.name}: {mb:.1f} MB, {len(scene.objects)} objects, {len(scene.rooms)} rooms")
    print(f"load_scene (parse + validate): {load_s:.1f} s wall, {load_cpu:.1f} s CPU, one thread")
    print(f"dipp scenes show (new process: imports + load + draw + PNG): {show_s:.1f} s wall, {show_cpu:.1f} s CPU "
          f"-> {png}")
    # CPU seconds are the one-core figure on a shared machine (wall time includes waiting for the core)
    print(f"target < 30 s on one core: {'met' if max(load_cpu, show_cpu) < 30 else 'NOT met'}")


if __name__ == "__main__":
    main()
