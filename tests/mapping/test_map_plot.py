import math

import numpy as np
import pytest

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, category_channel
from dipp.config import SensorConfig
from dipp.mapping import SemanticMapper
from dipp.viz.map_plot import (
    AGENT_RGB,
    EXPLORED_RGB,
    OBSTACLE_RGB,
    TRAIL_RGB,
    UNEXPLORED_RGB,
    MapGifRecorder,
    crop_box,
    map_rgb,
    save_map_png,
)
from dipp.viz.palette import CATEGORY_COLORS
from tests.mapping.synthetic import floor_and_wall

SENSOR = SensorConfig()


def small_map():
    mapper = SemanticMapper(SENSOR)
    mapper.reset((0.0, 0.0))
    return mapper


def test_picture_colours_each_channel_north_up():
    mapper = small_map()
    smap = mapper.map
    smap.data[CH_EXPLORED, 100:110, 100:110] = 1
    smap.data[CH_OBSTACLE, 105, 100:110] = 1
    smap.data[category_channel("bed"), 108, 108] = 1
    img = map_rgb(smap, scale=1, show_agent=False)
    assert img.shape == (480, 480, 3) and img.dtype == np.uint8
    # Row r of the map is image row 479 - r (north up).
    assert tuple(img[479 - 101, 101]) == EXPLORED_RGB
    assert tuple(img[479 - 105, 103]) == OBSTACLE_RGB
    bed = tuple(round(255 * v) for v in CATEGORY_COLORS["bed"])
    assert tuple(img[479 - 108, 108]) == bed
    assert tuple(img[0, 0]) == UNEXPLORED_RGB
    big = map_rgb(smap, box=(100, 110, 100, 110), scale=3, show_agent=False)
    assert big.shape == (30, 30, 3) and tuple(big[-1, 0]) == EXPLORED_RGB
    with pytest.raises(ValueError, match="crop box"):
        map_rgb(smap, box=(0, 500, 0, 10))


def test_agent_triangle_points_along_its_heading_and_trail_is_drawn():
    mapper = small_map()
    depth, sem = floor_and_wall(None, SENSOR)
    mapper.update(depth, sem, (0.0, 0.0, 0.0))
    smap = mapper.update(depth, sem, (0.5, 0.0, math.pi / 2))  # facing north
    box = crop_box(smap, margin=5)
    img = map_rgb(smap, box, scale=4)
    agent = np.argwhere(np.all(img == AGENT_RGB, axis=-1))
    trail = np.argwhere(np.all(img == TRAIL_RGB, axis=-1))
    assert len(agent) > 10 and len(trail) > 10
    # The triangle's tip is north (smaller image row) of its base: its row spread exceeds its width.
    assert np.ptp(agent[:, 0]) > np.ptp(agent[:, 1])
    # The trail runs west-east between the two poses.
    assert np.ptp(trail[:, 1]) > 3 * np.ptp(trail[:, 0])


def test_png_and_gif_are_written(tmp_path):
    import imageio.v3 as iio

    mapper = small_map()
    rec = MapGifRecorder(scale=2, goal="tv")
    for k in range(4):
        depth, sem = floor_and_wall(2.0 + k * 0.5, SENSOR, wall_category=5)
        smap = mapper.update(depth, sem, (0.3 * k, 0.0, 0.2 * k))
        rec.add(smap, rgb=np.full((SENSOR.height, SENSOR.width, 3), 40 * k, np.uint8))
    png = save_map_png(smap, tmp_path / "map.png", goal="tv")
    assert png.stat().st_size > 5000
    gif = rec.save(tmp_path / "ep.gif", fps=4)
    frames = iio.imread(gif)
    assert frames.shape[0] == 4 and frames.shape[-1] in (3, 4)
    # Every frame has the size of the union of the crops; the map grows over the episode.
    sizes = {f.shape for f in rec.frames()}
    assert len(sizes) == 1
    explored = [np.all(f[:, : f.shape[1] // 2] == EXPLORED_RGB, axis=-1).sum() for f in rec.frames()]
    assert explored[-1] > explored[0]
    with pytest.raises(ValueError, match="no frames"):
        MapGifRecorder().save(tmp_path / "none.gif")
