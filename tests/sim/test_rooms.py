"""The rooms of a scene as rasters, and the goal-in-room rates file the oracle-rooms agent reads."""

import json
from pathlib import Path

import numpy as np
import pytest

import dipp
from dipp.categories import GOAL_CATEGORIES, ROOM_TYPES
from dipp.sim.rooms import load_room_rates, room_rates_doc, room_type_rates
from dipp.sim.scene import load_scene

FLAT = Path(dipp.__file__).parent / "assets" / "scenes" / "flat-2bed.json"


def test_the_shipped_rates_load_and_say_where_they_came_from():
    rates, where = load_room_rates()
    assert rates.shape == (len(GOAL_CATEGORIES), len(ROOM_TYPES)) and "1000 houses" in where
    # the generator furnishes by room type: beds are in bedrooms, toilets in bathrooms
    assert rates[GOAL_CATEGORIES.index("bed"), ROOM_TYPES.index("bedroom")] > 0.9
    assert rates[GOAL_CATEGORIES.index("toilet"), ROOM_TYPES.index("bathroom")] > 0.9


def test_dipp_scenes_rates_writes_what_load_room_rates_reads(tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app

    folder = tmp_path / "houses"
    folder.mkdir()
    (folder / FLAT.name).write_text(FLAT.read_text())
    out = tmp_path / "rates.json"
    res = CliRunner().invoke(app, ["scenes", "rates", str(folder), "--out", str(out)])
    assert res.exit_code == 0, res.output
    rates, _ = load_room_rates(out)
    np.testing.assert_allclose(rates, room_type_rates([load_scene(FLAT)]), atol=1e-6)
    assert rates[GOAL_CATEGORIES.index("bed"), ROOM_TYPES.index("bedroom")] == 1.0  # both bedrooms hold a bed
    res = CliRunner().invoke(app, ["scenes", "rates", str(folder), "--out", str(out)])
    assert res.exit_code != 0  # kept unless --overwrite


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.update(format="other/1"), "format"),
    (lambda d: d.update(goals=["chair"]), "goals"),
    (lambda d: d["rates"][0].append(0.1), "rates"),
    (lambda d: d["rates"][2].__setitem__(1, 1.5), "rates"),
    (lambda d: d.update(rates="abc"), "rates"),
])
def test_a_bad_rates_file_is_refused_naming_the_field(tmp_path, edit, field):
    doc = room_rates_doc(np.full((len(GOAL_CATEGORIES), len(ROOM_TYPES)), 0.5), 3, "test")
    edit(doc)
    path = tmp_path / "r.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=f"{path}: {field}"):
        load_room_rates(path)
    with pytest.raises(ValueError, match="cannot read"):
        load_room_rates(tmp_path / "absent.json")
