from __future__ import annotations

import json
from pathlib import Path

import pytest

EXAMPLE_SCENE = Path(__file__).resolve().parents[1] / "src" / "dipp" / "assets" / "scenes" / "flat-2bed.json"


@pytest.fixture
def example_scene_path() -> Path:
    return EXAMPLE_SCENE


@pytest.fixture
def example_scene_dict() -> dict:
    return json.loads(EXAMPLE_SCENE.read_text())


def box_room_dict(w: float = 4.0, h: float = 3.0, objects: list | None = None) -> dict:
    """One rectangular room, [0, w] x [0, h]."""
    return {"format": "dipp-scene/1", "name": "box", "rooms": [
        {"id": "r", "type": "living_room", "polygon": [[0, 0], [w, 0], [w, h], [0, h]]}],
        "doors": [], "objects": objects or []}
