from __future__ import annotations

import dataclasses
import math
from collections import Counter

import numpy as np
import pytest
from scipy import ndimage
from shapely.geometry import Point

import dipp.sim.procgen as procgen
from dipp.categories import GOAL_CATEGORIES
from dipp.config import ProcgenConfig
from dipp.geometry.grid import rasterize_polygon
from dipp.sim.grid import scene_grids
from dipp.sim.procgen import SMALL_CATEGORIES, generate_house, generate_scenes, house_seed, scene_name
from dipp.sim.scene import (
    common_border,
    door_gap,
    load_scene,
    save_scene,
    scene_from_dict,
    scene_to_dict,
    validate_scene,
)
from dipp.sim.stats import is_open_plan

N_HOUSES = 50  # the statistical checks; the per-house geometric checks use the first 20


@pytest.fixture(scope="module")
def houses():
    """Houses of the v1 preset, whose priors the module docstring documents (the Gibson-matched
    defaults are checked below and in tests/sim/test_benchmark.py)."""
    return [generate_house(s, ProcgenConfig.v1()) for s in range(N_HOUSES)]


def _room_objects(scene, room):
    return [o for o in scene.objects if room.shape.covers(Point(o.center))]


# ------------------------------------------------------------------------------------ validity
def test_houses_are_valid_and_within_limits(houses):
    for seed, h in enumerate(houses[:20]):
        validate_scene(h, h.name)
        assert h.name == scene_name(seed) == f"proc-{seed:06d}"
        scene_from_dict(scene_to_dict(h))  # what is saved loads back
        cfg = ProcgenConfig.v1()
        assert cfg.min_rooms <= len(h.rooms) <= cfg.max_rooms
        assert cfg.min_area <= h.area() <= cfg.max_area
        xmin, ymin, xmax, ymax = h.bounds()
        assert max(xmax - xmin, ymax - ymin) <= cfg.max_extent + 1e-9
        assert {r.type for r in h.rooms} >= {"living_room", "kitchen", "bathroom"}


def test_navigable_space_is_one_component_reaching_every_room(houses):
    for h in houses[:20]:
        g = scene_grids(h)
        labels, n = ndimage.label(g.navigable, structure=np.ones((3, 3)))
        assert n == 1, f"{h.name}: {n} navigable components"
        for r in h.rooms:
            assert (g.navigable & rasterize_polygon(g.spec, np.asarray(r.polygon))).any(), f"{h.name}: {r.id}"


def test_doors_fit_the_agent_and_sit_away_from_corners(houses):
    for h in houses[:20]:
        for d in h.doors:
            assert d.width >= 0.8 - 1e-9
            if is_open_plan(h, d):
                continue
            border = common_border(h.room(d.rooms[0]), h.room(d.rooms[1]))
            gap = door_gap(h, d)
            s0, s1 = border.project(Point(gap.coords[0])), border.project(Point(gap.coords[-1]))
            assert min(s0, s1) >= 0.29 and border.length - max(s0, s1) >= 0.29, f"{h.name}: {d}"


def test_furniture_keeps_door_fronts_free(houses):
    for h in houses[:20]:
        floor_objects = [o.footprint for o in h.objects if o.elevation == 0]
        for d in h.doors:
            zone = door_gap(h, d).buffer(0.6, cap_style="flat")  # 0.6 m on both sides of the gap
            for fp in floor_objects:
                assert fp.intersection(zone).area < 1e-6, f"{h.name}: furniture in front of {d}"


# -------------------------------------------------------------------------------- determinism
def test_same_seed_gives_the_same_file(houses, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    save_scene(generate_house(7, ProcgenConfig.v1()), a)
    save_scene(houses[7], b)  # made earlier in another order: the seed alone decides
    assert a.read_bytes() == b.read_bytes()
    assert load_scene(a).extras["generator"]["seed"] == 7


def test_different_seeds_give_different_houses(houses):
    def body(h):
        d = scene_to_dict(h)
        d.pop("name"), d.pop("generator")
        return repr(d)

    bodies = [body(h) for h in houses[:20]]
    assert len(set(bodies)) == len(bodies)
    assert len({len(h.rooms) for h in houses}) >= 5  # not one plan reshuffled
    assert len({h.extras["generator"]["layout"] for h in houses}) >= 3


# ----------------------------------------------------------------------------------- priors
def test_room_sizes_and_structure(houses):
    beds, baths, bedroom_doors = [], [], Counter()
    for h in houses:
        types = {r.id: r.type for r in h.rooms}
        for r in h.rooms:
            (beds if r.type == "bedroom" else baths if r.type == "bathroom" else []).append(r.shape.area)
        if "hallway" in types.values():
            for r in h.rooms:
                if r.type == "bedroom":
                    onto = {types[x] for d in h.doors if r.id in d.rooms for x in d.rooms if x != r.id}
                    bedroom_doors["hallway" if "hallway" in onto else "other"] += 1
    assert beds and min(beds) >= 9.0 - 1e-6 and max(beds) <= 20.0 + 1e-6
    assert baths and max(baths) <= 10.0 + 1e-6 and np.median(baths) < np.median(beds)
    # the private rooms open onto the corridor spine
    assert bedroom_doors["hallway"] >= 0.75 * sum(bedroom_doors.values())
    assert any(is_open_plan(h, d) for h in houses for d in h.doors
               if {h.room(d.rooms[0]).type, h.room(d.rooms[1]).type} <= set(procgen.PUBLIC))


def test_furniture_by_room_type(houses):
    living_with_couch = living = 0
    for h in houses:
        for r in h.rooms:
            cats = Counter(o.category for o in _room_objects(h, r))
            if r.type == "bedroom":
                assert cats["bed"] >= 1, f"{h.name}: {r.id}"
            elif r.type == "bathroom":
                assert cats["toilet"] >= 1 and cats["sink"] >= 1, f"{h.name}: {r.id}"
            elif r.type == "kitchen":
                assert min(cats["oven"], cats["refrigerator"], cats["sink"]) >= 1, f"{h.name}: {r.id}"
            elif r.type == "dining_room":
                assert cats["dining_table"] >= 1 and cats["chair"] >= 2, f"{h.name}: {r.id}"
            elif r.type == "office":
                assert cats["desk"] >= 1 and cats["chair"] >= 1, f"{h.name}: {r.id}"
            elif r.type == "living_room":
                living += 1
                living_with_couch += cats["couch"] >= 1
            # what the model should learn: where a toilet or a bed is likely
            assert not cats["toilet"] or r.type == "bathroom"
            assert not cats["bed"] or r.type == "bedroom"
            assert not (cats["oven"] or cats["refrigerator"]) or r.type == "kitchen"
    assert living_with_couch >= 0.8 * living


def test_small_objects_stand_on_supports(houses):
    n_small = 0
    for h in houses[:20]:
        for o in h.objects:
            if o.category in SMALL_CATEGORIES:
                n_small += 1
                assert o.elevation > 0, f"{h.name}: {o}"
            if o.elevation > 0:  # small objects and tvs
                fp = o.footprint
                supports = [s for s in h.objects if s is not o and abs(s.top - o.elevation) < 0.02
                            and s.footprint.buffer(1e-6).covers(fp)]
                assert supports, f"{h.name}: {o} stands on nothing"
    assert n_small >= 100


def test_chairs_face_their_table(houses):
    checked = 0
    for h in houses[:20]:
        tables = [o for o in h.objects if o.category == "dining_table"]
        for t in tables:
            tb = t.footprint
            for c in h.objects:
                if c.category == "chair" and c.footprint.distance(tb) < 0.2:
                    front = np.array([-math.sin(c.yaw), math.cos(c.yaw)])
                    to_table = np.subtract(t.center, c.center)
                    assert front @ to_table > 0.5 * np.linalg.norm(to_table), f"{h.name}: {c}"
                    checked += 1
    assert checked >= 20


def test_goals_are_frequent_but_not_certain(houses):
    present = {g: sum(any(o.category == g for o in h.objects) for h in houses) / len(houses)
               for g in GOAL_CATEGORIES}
    assert all(f > 0.5 for f in present.values()), present
    assert any(f < 1.0 for f in present.values()), present


# ------------------------------------------------------------------------------------- config
def test_config_limits_and_density_are_honoured():
    cfg = ProcgenConfig(max_rooms=5, max_area=90.0, furniture_density=0.0)
    for s in range(4):
        h = generate_house(s, cfg)
        validate_scene(h)
        assert len(h.rooms) <= 5 and h.area() <= 90.0
        cats = Counter(o.category for o in h.objects)
        assert not cats["potted_plant"] and not cats["wardrobe"] and not cats["tv"]  # optional pieces only
        assert cats["toilet"] >= 1 and cats["refrigerator"] >= 1  # the required ones stay
        assert h.extras["generator"]["config"]["max_rooms"] == 5


def test_bad_input_is_refused(tmp_path):
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="seed"):
            generate_house(seed)
    with pytest.raises(ValueError, match="ProcgenConfig"):
        generate_house(0, cfg={"max_rooms": 5})
    with pytest.raises(ValueError, match="min_rooms"):
        ProcgenConfig(min_rooms=2)
    with pytest.raises(ValueError, match="count"):
        generate_scenes(tmp_path, -1)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        generate_scenes(tmp_path / "file", 1)


# ---------------------------------------------------------------------------------- scene sets
def test_house_seeds_do_not_depend_on_the_set_size():
    seeds = [house_seed(5, i) for i in range(4)]
    assert len(set(seeds)) == 4
    assert seeds == [house_seed(5, i) for i in range(4)]
    assert house_seed(6, 0) not in seeds


def test_generate_scenes_writes_named_files_and_resumes(tmp_path, monkeypatch):
    paths = generate_scenes(tmp_path, 2, seed=5, progress=False)
    assert [p.name for p in paths] == ["proc-s5-00000.json", "proc-s5-00001.json"]
    first = paths[0].read_bytes()
    house = dataclasses.replace(generate_house(house_seed(5, 0)), name="proc-s5-00000")
    save_scene(house, tmp_path / "again.json")
    assert (tmp_path / "again.json").read_bytes() == first

    made = []
    real = procgen.generate_house
    monkeypatch.setattr(procgen, "generate_house", lambda s, cfg: made.append(s) or real(s, cfg))
    paths3 = generate_scenes(tmp_path, 3, seed=5, progress=False)
    assert paths3[:2] == paths and made == [house_seed(5, 2)]  # only the missing house is made
    assert paths[0].read_bytes() == first


def test_sets_from_different_seeds_share_no_house():
    # train and val sets come from different --seed values: their house seeds must not collide
    train = {house_seed(0, i) for i in range(2000)}
    val = {house_seed(1000, i) for i in range(2000)}
    assert len(train) == 2000 and not train & val


def test_the_v1_preset_is_val_v1s_distribution_and_records_as_before():
    from dipp.sim.procgen import recorded_config
    from dipp.sim.valsets import SHIPPED

    assert "size_scale" not in recorded_config(ProcgenConfig.v1())
    assert recorded_config(ProcgenConfig())["wings_p"] == ProcgenConfig().wings_p
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = generate_scenes(d, 2, 1000, ProcgenConfig.v1(), progress=False)[1]
        assert Path(p).read_bytes() == (SHIPPED / "scenes" / Path(p).name).read_bytes()


def test_gibson_houses_have_wings_loops_and_clutter():
    import networkx as nx

    layouts, loops, extents = set(), 0, []
    for i in range(12):
        sc = generate_house(house_seed(2000, i), ProcgenConfig())
        layouts.add(sc.extras["generator"]["layout"])
        g = nx.MultiGraph([d.rooms for d in sc.doors])
        loops += len(nx.cycle_basis(nx.Graph(g))) > 0
        x0, y0, x1, y1 = sc.bounds()
        extents.append(max(x1 - x0, y1 - y0))
        validate_scene(sc, sc.name)
        g = scene_grids(sc)
        assert ndimage.label(g.navigable, structure=np.ones((3, 3)))[1] == 1
        cfg = ProcgenConfig()
        assert cfg.min_area <= sc.area() <= cfg.max_area and max(x1 - x0, y1 - y0) <= cfg.max_extent + 1e-9
        floor = [o.footprint for o in sc.objects if o.elevation == 0]
        for d in sc.doors:  # door fronts stay free, loop doors included
            zone = door_gap(sc, d).buffer(0.6, cap_style="flat")
            assert all(fp.intersection(zone).area < 1e-6 for fp in floor), f"{sc.name}: furniture in front of {d}"
    assert "wings" in layouts and loops >= 2 and max(extents) > 24.0
    v1 = [generate_house(house_seed(2000, i), ProcgenConfig.v1()) for i in range(6)]
    assert all(s.extras["generator"]["layout"] != "wings" for s in v1)


def test_the_low_obstacles_preset_adds_pieces_the_mapper_cannot_see():
    from dipp.config import GridConfig, ProcgenConfig
    from dipp.sim.procgen import generate_house

    cfg = ProcgenConfig.preset("low-obstacles")
    band = GridConfig().obstacle_min_height
    low = 0
    for seed in range(3):
        scene = generate_house(seed, cfg)
        low += sum(1 for o in scene.objects if o.elevation == 0.0 and o.top < band)
    assert low >= 5  # Poisson(1.5) per room over three houses
    plain = generate_house(0, ProcgenConfig())
    assert not [o for o in plain.objects if o.elevation == 0.0 and o.top < band]
