import numpy as np

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, category_channel
from dipp.geometry.grid import GridSpec, largest_component, transfer
from dipp.sim.grid import scene_grids
from dipp.sim.scene import load_scene, scene_from_dict
from tests.conftest import box_room_dict


def test_gridspec_round_trip_and_offsets():
    spec = GridSpec.covering((0.0, 0.0, 4.0, 3.0), 0.05, margin=0.5)
    assert spec.origin == (-0.5, -0.5)
    rc = spec.world_to_cell((1.0, 2.0))
    assert tuple(rc) == (50, 30)
    assert np.allclose(spec.cell_to_world(rc), (1.025, 2.025))
    other = GridSpec.centred((1.0, 1.0), 0.05, 60)
    dr, dc = spec.offset_to(other)
    a = np.zeros(spec.shape, int)
    a[rc[0], rc[1]] = 7
    b = transfer(a, spec, other)
    rc2 = other.world_to_cell((1.0, 2.0))
    assert (rc2 == rc + np.array([dr, dc])).all() and b[rc2[0], rc2[1]] == 7


def test_box_room_navigable_respects_radius():
    g = scene_grids(scene_from_dict(box_room_dict(4.0, 3.0)))
    nav = np.argwhere(g.navigable)
    xy = g.spec.cell_to_world(nav)
    # inner wall faces are at 0.05 and w - 0.05; the centre stays 0.18 m away from them (to a cell)
    assert xy[:, 0].min() >= 0.05 + 0.18 - 0.05 and xy[:, 0].max() <= 3.95 - 0.18 + 0.05
    assert xy[:, 1].min() >= 0.05 + 0.18 - 0.05 and xy[:, 1].max() <= 2.95 - 0.18 + 0.05
    assert largest_component(g.navigable).sum() == g.navigable.sum()


def test_complete_map_channels(example_scene_path):
    scene = load_scene(example_scene_path)
    g = scene_grids(scene)
    m = g.semantic_map
    assert m.shape[0] == 19 and m.dtype == np.uint8
    assert m[CH_OBSTACLE][g.walls].all()
    assert m[CH_EXPLORED][g.floor].all()
    toilet = scene.objects[[o.category for o in scene.objects].index("toilet")]
    rc = g.spec.world_to_cell(toilet.center)
    assert m[category_channel("toilet"), rc[0], rc[1]] == 1
    assert g.instance_map[rc[0], rc[1]] == scene.objects.index(toilet)
    # the clock on the nightstand: elevated, still in the obstacle band (0.55-0.75 m)
    clock_rc = g.spec.world_to_cell(scene.objects[[o.category for o in scene.objects].index("clock")].center)
    assert m[category_channel("clock"), clock_rc[0], clock_rc[1]] == 1
    # every room's navigable space is one connected component
    assert largest_component(g.navigable).sum() >= g.navigable.sum() - 2
