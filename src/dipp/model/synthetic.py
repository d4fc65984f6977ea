"""A small deterministic stand-in for the training pairs, for tests and CPU smoke runs until the
dataset stage's real pairs exist. Same item contract as the real dataset:
{"map": (19, S, S) float32 in [0, 1], "goal": int64 scalar, "target": (2, S, S) = [U_topo, U_nav],
"nodes": (N, 2) float32 ground-truth node cells (row, col)}.

Each map has 2-4 rectangular rooms (walls on the obstacle channel, interiors explored), the agent
mark and a short trail, and two blobs of distinct goal categories in different rooms. U_topo is a
smooth bump at every room centre; U_nav a bump at the blob of the item's goal, so the goal matters.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from dipp.categories import CH_CURRENT, CH_EXPLORED, CH_OBSTACLE, CH_PAST, NUM_GOALS, NUM_MAP_CHANNELS, category_channel


def _bump(size: int, centre: tuple[float, float], sigma: float) -> np.ndarray:
    r, c = np.mgrid[0:size, 0:size].astype(np.float32)
    return np.exp(-((r - centre[0]) ** 2 + (c - centre[1]) ** 2) / (2 * sigma**2)).astype(np.float32)


def make_pair(size: int, rng: np.random.Generator) -> dict[str, np.ndarray | int]:
    m = np.zeros((NUM_MAP_CHANNELS, size, size), np.float32)
    # split the square into 2 x 2 cells at random cut lines; rooms sit inside a random subset of them
    cut_r, cut_c = (int(rng.uniform(0.38, 0.62) * size) for _ in range(2))
    quads = [(0, cut_r, 0, cut_c), (0, cut_r, cut_c, size), (cut_r, size, 0, cut_c), (cut_r, size, cut_c, size)]
    chosen = rng.choice(4, size=int(rng.integers(2, 5)), replace=False)
    inset = max(1, size // 16)
    rooms = []
    for q in sorted(chosen):
        r0, r1, c0, c1 = quads[q]
        r0 += int(rng.integers(1, inset + 1))
        r1 -= int(rng.integers(1, inset + 1))
        c0 += int(rng.integers(1, inset + 1))
        c1 -= int(rng.integers(1, inset + 1))
        rooms.append((r0, r1, c0, c1))
        m[CH_OBSTACLE, r0:r1, c0:c1] = 1.0
        m[CH_OBSTACLE, r0 + 1:r1 - 1, c0 + 1:c1 - 1] = 0.0  # walls = the rectangle's border
        m[CH_EXPLORED, r0:r1, c0:c1] = 1.0
    centres = np.array([((r0 + r1 - 1) / 2, (c0 + c1 - 1) / 2) for r0, r1, c0, c1 in rooms], np.float32)
    topo = np.zeros((size, size), np.float32)
    for (r0, r1, c0, c1), ctr in zip(rooms, centres, strict=True):
        topo = np.maximum(topo, _bump(size, tuple(ctr), 0.25 * min(r1 - r0, c1 - c0)))
    # two goal objects of distinct categories in two different rooms; the item asks for one of them
    cats = rng.choice(NUM_GOALS, size=2, replace=False)
    room_idx = rng.choice(len(rooms), size=2, replace=False)
    blobs = []
    half = size // 32  # blob half-width; 0 gives one-cell blobs on small grids
    for cat, ri in zip(cats, room_idx, strict=True):
        r0, r1, c0, c1 = rooms[ri]
        br = int(rng.integers(r0 + 1 + half, r1 - 1 - half))
        bc = int(rng.integers(c0 + 1 + half, c1 - 1 - half))
        m[category_channel(int(cat)), br - half:br + half + 1, bc - half:bc + half + 1] = 1.0
        blobs.append((br, bc))
    which = int(rng.integers(2))
    nav = _bump(size, blobs[which], size / 8)
    # agent at a random explored cell of the first room, with a short straight trail behind it
    r0, r1, c0, c1 = rooms[0]
    ar, ac = int(rng.integers(r0 + 1, r1 - 1)), int(rng.integers(c0 + 1, c1 - 1))
    m[CH_CURRENT, ar, ac] = 1.0
    m[CH_PAST, ar, max(c0 + 1, ac - size // 8):ac + 1] = 1.0
    return {"map": m, "goal": int(cats[which]), "target": np.stack([topo, nav]), "nodes": centres}


class SyntheticPairs(Dataset):
    """``n`` synthetic pairs on a ``size`` x ``size`` grid; item i depends only on (seed, i)."""

    def __init__(self, n: int, size: int = 64, seed: int = 0):
        if size < 16:
            raise ValueError(f"SyntheticPairs needs size >= 16, got {size}")
        self.n, self.size, self.seed = int(n), int(size), int(seed)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < self.n:
            raise IndexError(i)
        p = make_pair(self.size, np.random.default_rng([self.seed, i]))
        return {"map": torch.from_numpy(p["map"]), "goal": torch.tensor(p["goal"], dtype=torch.long),
                "target": torch.from_numpy(p["target"]), "nodes": torch.from_numpy(p["nodes"])}
