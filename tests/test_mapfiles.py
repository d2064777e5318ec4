"""map_server YAML + PGM round trip, PNG pictures, and every read error."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from hoverfly.io.mapfiles import (
    MapFileError,
    map_picture,
    read_map_server,
    trinary_image,
    write_map_png,
    write_map_server,
    write_map_server_masks,
)
from hoverfly.mapping.grid import GridConfig, OccupancyGrid


def _grid() -> OccupancyGrid:
    g = OccupancyGrid(GridConfig(resolution_m=0.1, chunk_cells=16), origin_xy_m=(-3.0, 1.0))
    # One return at a known world point, seen from a sensor at (1, 2).
    for _ in range(3):
        g.insert_scan([1.0, 2.0, 0.5], np.array([[2.0, 0.0], [0.0, 1.5], [-1.0, -0.5]]))
    return g


def test_round_trip_keeps_cells_origin_and_resolution(tmp_path: Path) -> None:
    g = _grid()
    yaml_path, pgm_path = write_map_server(tmp_path / "map.yaml", g)
    assert pgm_path == tmp_path / "map.pgm" and pgm_path.read_bytes().startswith(b"P5")
    meta = yaml.safe_load(yaml_path.read_text())
    assert meta["image"] == "map.pgm" and meta["mode"] == "trinary" and meta["negate"] == 0
    assert meta["origin"][2] == 0.0 and meta["resolution"] == pytest.approx(0.1)
    m = read_map_server(yaml_path)
    assert m.shape == g.shape
    assert m.origin_xy_m == pytest.approx(g.origin_xy_m) and m.resolution_m == pytest.approx(0.1)
    assert np.array_equal(m.occupied_mask(), g.occupied_mask())
    assert np.array_equal(m.free_mask(), g.free_mask())
    assert np.array_equal(m.unknown_mask(), g.unknown_mask())
    # The known return lands in the right world cell after write + read.
    c, s = np.cos(0.5), np.sin(0.5)
    hit_xy = np.array([1.0 + 2.0 * c, 2.0 + 2.0 * s])
    occ = m.occupied_points_xy()
    assert np.min(np.max(np.abs(occ - hit_xy), axis=1)) <= 0.05 + 1e-9
    assert np.allclose(np.sort(occ, axis=0), np.sort(g.occupied_points_xy(), axis=0))
    assert np.isnan(m.probability[m.unknown_mask()]).all()


def test_image_rows_are_flipped_and_pixel_values() -> None:
    occ = np.zeros((3, 4), dtype=bool)
    free = np.zeros((3, 4), dtype=bool)
    occ[0, 0] = True  # lowest y: bottom row of the image
    free[2, :] = True  # highest y: top row
    img = trinary_image(occ, free)
    assert img[2, 0] == 0 and img[1, 1] == 205 and list(img[0]) == [254] * 4
    with pytest.raises(ValueError, match="same shape"):
        trinary_image(occ, free[:2])


def test_stem_and_pgm_paths_and_empty_grid(tmp_path: Path) -> None:
    occ = np.eye(4, dtype=bool)
    y1, p1 = write_map_server_masks(tmp_path / "a", occ, ~occ, (0.5, -0.5), 0.05)
    y2, p2 = write_map_server_masks(tmp_path / "b.pgm", occ, ~occ, (0.5, -0.5), 0.05)
    assert (y1.name, p1.name, y2.name, p2.name) == ("a.yaml", "a.pgm", "b.yaml", "b.pgm")
    assert np.array_equal(read_map_server(y2).occupied_mask(), occ)
    with pytest.raises(MapFileError, match="empty"):
        write_map_server(tmp_path / "e.yaml", OccupancyGrid(GridConfig()))
    with pytest.raises(MapFileError, match="empty"):
        write_map_png(tmp_path / "e.png", OccupancyGrid(GridConfig()))
    with pytest.raises(MapFileError, match="resolution_m"):
        write_map_server_masks(tmp_path / "c", occ, ~occ, (0.0, 0.0), 0.0)
    with pytest.raises(MapFileError, match="origin_xy_m"):
        write_map_server_masks(tmp_path / "c", occ, ~occ, (0.0, float("nan")), 0.1)


def test_scale_mode_and_negate(tmp_path: Path) -> None:
    img = np.array([[0, 100, 255]], dtype=np.uint8)
    Image.fromarray(img).save(tmp_path / "m.png")
    base = {"image": "m.png", "resolution": 0.1, "origin": [0, 0, 0], "occupied_thresh": 0.65, "free_thresh": 0.2}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump({**base, "mode": "scale"}))
    m = read_map_server(tmp_path / "s.yaml")
    assert m.occupancy[0].tolist()[0] == 100 and m.occupancy[0].tolist()[2] == 0
    assert 0 < m.occupancy[0, 1] < 100 and m.probability[0, 1] == pytest.approx(155 / 255)
    (tmp_path / "n.yaml").write_text(yaml.safe_dump({**base, "negate": 1}))
    n = read_map_server(tmp_path / "n.yaml")
    assert n.occupancy[0].tolist() == [0, -1, 100]


def test_png_picture_colours_and_trajectory(tmp_path: Path) -> None:
    g = _grid()
    p = write_map_png(tmp_path / "map.png", g, trajectory_xy_m=np.array([[1.0, 2.0], [1.5, 2.2]]), scale=3)
    with Image.open(p) as im:
        assert im.size == (g.shape[1] * 3, g.shape[0] * 3)
        rgb = np.asarray(im.convert("RGB"))
    colours = {tuple(c) for c in rgb.reshape(-1, 3)}
    assert {(0, 0, 0), (255, 255, 255), (190, 190, 190), (220, 30, 30)} <= colours
    pic = map_picture(np.zeros((2, 2), bool), np.ones((2, 2), bool))
    assert np.asarray(pic).min() == 255
    with pytest.raises(ValueError, match="scale"):
        map_picture(np.zeros((2, 2), bool), np.ones((2, 2), bool), scale=0)
    with pytest.raises(ValueError, match="trajectory_xy_m"):
        map_picture(np.zeros((2, 2), bool), np.ones((2, 2), bool), trajectory_xy_m=np.zeros(3))


GOOD = {
    "image": "m.pgm",
    "resolution": 0.05,
    "origin": [1.0, 2.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
    "mode": "trinary",
}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"image": None}, "missing field 'image'"),
        ({"resolution": None}, "missing field 'resolution'"),
        ({"origin": None}, "missing field 'origin'"),
        ({"occupied_thresh": None}, "missing field 'occupied_thresh'"),
        ({"image": 3}, "field 'image'"),
        ({"resolution": -1.0}, "field 'resolution'"),
        ({"resolution": "a"}, "field 'resolution'"),
        ({"origin": [0.0, 1.0]}, r"field 'origin'.*\[x, y, yaw\]"),
        ({"origin": [0.0, "x", 0.0]}, "field 'origin'"),
        ({"free_thresh": 1.5}, "field 'free_thresh'"),
        ({"free_thresh": 0.9}, "free_thresh .* must be <= occupied_thresh"),
        ({"negate": 2}, "field 'negate'"),
        ({"mode": "raw"}, "field 'mode' = 'raw': must be one of trinary, scale"),
        ({"image": "absent.pgm"}, "field 'image' names .*absent.pgm, which does not exist"),
        ({"image": "junk.pgm"}, "field 'image' names .*junk.pgm, which is not a readable image"),
    ],
)
def test_read_errors_name_file_and_field(tmp_path: Path, change: dict[str, object], match: str) -> None:
    write_map_server_masks(tmp_path / "m", np.eye(3, dtype=bool), np.zeros((3, 3), bool), (1.0, 2.0), 0.05)
    (tmp_path / "junk.pgm").write_bytes(b"not an image")
    meta = {**GOOD, **change}
    meta = {k: v for k, v in meta.items() if v is not None}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(meta))
    with pytest.raises(MapFileError, match=match) as err:
        read_map_server(path)
    assert "bad.yaml" in str(err.value)


def test_read_errors_for_bad_files(tmp_path: Path) -> None:
    with pytest.raises(MapFileError, match="no such map file"):
        read_map_server(tmp_path / "none.yaml")
    (tmp_path / "x.yaml").write_text("image: [unclosed\n")
    with pytest.raises(MapFileError, match=r"x\.yaml: not valid YAML"):
        read_map_server(tmp_path / "x.yaml")
    (tmp_path / "l.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(MapFileError, match=r"l\.yaml: expected a mapping"):
        read_map_server(tmp_path / "l.yaml")
    with pytest.raises(MapFileError, match="non-empty 2-D"):
        write_map_server_masks(tmp_path / "z", np.zeros((0, 3), bool), np.zeros((0, 3), bool), (0.0, 0.0), 0.1)
