"""Hand-built scenes of known layout, for tests and benchmarks."""

from __future__ import annotations


def grid_house(nx: int = 4, ny: int = 3, size: float = 3.0) -> dict:
    """A dipp-scene/1 dict of nx x ny square bedrooms joined by doors along every row and up the first
    column, each with a chair and a cabinet (2 objects per room)."""
    rooms, doors, objects = [], [], []
    for j in range(ny):
        for i in range(nx):
            x0, y0 = i * size, j * size
            rooms.append({"id": f"r{i}_{j}", "type": "bedroom",
                          "polygon": [[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size]]})
            objects.append({"category": "chair", "center": [x0 + 1.0, y0 + 1.0], "size": [0.45, 0.45, 0.9]})
            objects.append({"category": "cabinet", "center": [x0 + 2.0, y0 + 2.0], "size": [0.6, 0.4, 1.2]})
            if i > 0:
                doors.append({"rooms": [f"r{i - 1}_{j}", f"r{i}_{j}"], "center": [x0, y0 + size / 2], "width": 0.9})
        if j > 0:
            doors.append({"rooms": [f"r0_{j - 1}", f"r0_{j}"], "center": [size / 2, j * size], "width": 0.9})
    return {"format": "dipp-scene/1", "name": "grid", "rooms": rooms, "doors": doors, "objects": objects}
