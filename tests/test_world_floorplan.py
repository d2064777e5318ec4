"""Floor-plan import from PGM/PNG images and ROS map_server YAML files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from hoverfly.world.floorplan import load_floorplan
from hoverfly.world.model import WorldError
from hoverfly.world.occupancy import true_occupancy
from hoverfly.world.resolve import resolve_world

RES = 0.1


def plan_pixels() -> np.ndarray:
    """A 30 x 40 px (rows x cols) plan: closed border, an inner wall with a door, a pillar; 0 = black = wall."""
    img = np.full((30, 40), 254, dtype=np.uint8)
    img[0, :] = img[-1, :] = 0
    img[:, 0] = img[:, -1] = 0
    img[:, 25] = 0
    img[12:18, 25] = 254  # door
    img[5:8, 5:9] = 10  # pillar, dark grey
    img[20:22, 30:32] = 205  # unknown (map_server grey): not a wall
    return img


def save_pgm(tmp_path: Path, pixels: np.ndarray, name: str = "plan.pgm") -> Path:
    path = tmp_path / name
    Image.fromarray(pixels).save(path)
    return path


def test_pgm_walls_match_pixels(tmp_path: Path) -> None:
    px = plan_pixels()
    w = load_floorplan(save_pgm(tmp_path, px), resolution_m_per_px=RES, wall_height_m=2.5)
    assert w.name == "plan" and w.ceiling_z_m == 2.5 and w.floor_z_m == 0.0
    assert all((p.z_min_m, p.z_max_m, p.kind) == (0.0, 2.5, "wall") for p in w.prisms)
    assert w.bounds_xy_m() == pytest.approx((0.0, 0.0, 4.0, 3.0))
    # Rasterising the world again on the pixel grid gives the occupied pixels back, row 0 at the top.
    grid = true_occupancy(w, 1.0, resolution_m=RES, bounds_xy_m=(0.0, 0.0, 4.0, 3.0))
    expected = np.flipud((255.0 - px) / 255.0 > 0.65)
    assert np.array_equal(grid.occupied, expected)
    # Merged into rectangles: far fewer prisms than occupied pixels.
    assert len(w.prisms) <= 8 < int(expected.sum())


def test_start_is_free_and_most_open(tmp_path: Path) -> None:
    w = load_floorplan(save_pgm(tmp_path, plan_pixels()), resolution_m_per_px=RES)
    assert w.start_xyz_yaw is not None
    x, y, z, yaw = w.start_xyz_yaw
    assert (z, yaw) == (1.0, 0.0)
    grid = true_occupancy(w, 1.0, resolution_m=RES, bounds_xy_m=(0.0, 0.0, 4.0, 3.0))
    assert not grid.is_occupied(x, y)
    # The left room (24 x 28 free px) is more open than the right one (14 x 28).
    assert x < 2.5
    assert 1.0 <= y <= 2.0


def test_origin_negate_and_threshold(tmp_path: Path) -> None:
    px = plan_pixels()
    path = save_pgm(tmp_path, 255 - px, "neg.pgm")
    w = load_floorplan(path, resolution_m_per_px=0.05, origin_xy_m=(-1.0, 2.0), negate=True)
    assert w.bounds_xy_m() == pytest.approx((-1.0, 2.0, 1.0, 3.5))
    # A stricter threshold drops the dark-grey pillar (p = 245/255 ~ 0.96) but keeps black walls.
    strict = load_floorplan(save_pgm(tmp_path, px), resolution_m_per_px=0.05, occupied_threshold=0.97)
    assert len(strict.prisms) < len(load_floorplan(save_pgm(tmp_path, px), resolution_m_per_px=0.05).prisms)


def test_colour_png(tmp_path: Path) -> None:
    rgb = np.repeat(plan_pixels()[:, :, None], 3, axis=2)
    path = tmp_path / "plan.png"
    Image.fromarray(rgb).save(path)
    w = load_floorplan(path, resolution_m_per_px=RES)
    grey = load_floorplan(save_pgm(tmp_path, plan_pixels()), resolution_m_per_px=RES)
    assert len(w.prisms) == len(grey.prisms)


def write_map_yaml(tmp_path: Path, body: str, image: str = "maps/plan.pgm") -> Path:
    (tmp_path / "maps").mkdir(exist_ok=True)
    save_pgm(tmp_path / "maps", plan_pixels())
    path = tmp_path / "maps" / "site.yaml"
    path.write_text(f"image: {Path(image).name}\n{body}" if image else body)
    return path


def test_map_server_yaml(tmp_path: Path) -> None:
    path = write_map_yaml(
        tmp_path, "resolution: 0.05\norigin: [-2.0, -1.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    w = load_floorplan(path)
    assert w.name == "site" and w.source == str(path)
    assert w.bounds_xy_m() == pytest.approx((-2.0, -1.0, 0.0, 0.5))
    assert resolve_world(str(path)).bounds_xy_m() == pytest.approx(w.bounds_xy_m())
    # An explicit resolution overrides the YAML's.
    assert load_floorplan(path, resolution_m_per_px=0.1).bounds_xy_m() == pytest.approx((-2.0, -1.0, 2.0, 2.0))


def test_map_yaml_origin_yaw_rotates(tmp_path: Path) -> None:
    path = write_map_yaml(tmp_path, f"resolution: 0.1\norigin: [1.0, 0.0, {math.pi / 2}]\n")
    w = load_floorplan(path)
    assert w.bounds_xy_m() == pytest.approx((-2.0, 0.0, 1.0, 4.0), abs=1e-9)
    assert w.start_xyz_yaw is not None and w.start_xyz_yaw[3] == pytest.approx(math.pi / 2)


def test_resolve_images(tmp_path: Path) -> None:
    path = save_pgm(tmp_path, plan_pixels())
    assert len(resolve_world(str(path), resolution_m_per_px=RES, wall_height_m=2.0).prisms) > 0
    with pytest.raises(WorldError, match=r"plan.pgm: a plain image needs resolution_m_per_px"):
        resolve_world(str(path))


def test_plain_image_errors(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"plan.pgm: a plain image needs resolution_m_per_px \(metres per pixel\)"):
        load_floorplan(save_pgm(tmp_path, plan_pixels()))
    with pytest.raises(WorldError, match=r"missing.pgm: floor-plan file not found"):
        load_floorplan(tmp_path / "missing.pgm", resolution_m_per_px=RES)
    (tmp_path / "junk.png").write_bytes(b"not an image at all")
    with pytest.raises(WorldError, match=r"junk.png: not a readable image"):
        load_floorplan(tmp_path / "junk.png", resolution_m_per_px=RES)
    blank = save_pgm(tmp_path, np.full((10, 10), 254, dtype=np.uint8), "blank.pgm")
    with pytest.raises(WorldError, match=r"blank.pgm: no occupied pixels .*check negate and the thresholds"):
        load_floorplan(blank, resolution_m_per_px=RES)
    with pytest.raises(WorldError, match=r"resolution \(-0.1\) must be a finite number > 0"):
        load_floorplan(save_pgm(tmp_path, plan_pixels()), resolution_m_per_px=-0.1)
    with pytest.raises(WorldError, match=r"wall_height_m \(0.0\) must be a finite number > 0"):
        load_floorplan(save_pgm(tmp_path, plan_pixels()), resolution_m_per_px=RES, wall_height_m=0.0)


@pytest.mark.parametrize(
    ("body", "image", "match"),
    [
        ("resolution: 0.05\n", "", r"site.yaml: missing required key 'image'"),
        ("origin: [0, 0, 0]\n", "maps/plan.pgm", r"site.yaml: missing required key 'resolution'"),
        ("resolution: fine\n", "maps/plan.pgm", r"site.yaml: resolution: expected a finite number, got 'fine'"),
        ("resolution: 0.05\norigin: [0, 0, 0, 0]\n", "maps/plan.pgm", r"origin: expected \[x, y, yaw\]"),
        ("resolution: 0.05\norigin: [0, a, 0]\n", "maps/plan.pgm", r"origin: expected \[x, y, yaw\] numbers"),
        ("resolution: 0.05\nnegate: 2\n", "maps/plan.pgm", r"site.yaml: negate: expected 0 or 1, got 2"),
        ("resolution: 0.05\nmode: raw\n", "maps/plan.pgm", r"mode: 'raw' is not supported; allowed: trinary, scale"),
        ("resolution: 0.05\nfree_thresh: 0.9\n", "maps/plan.pgm", r"free_thresh \(0.9\) <= occupied_thresh \(0.65\)"),
        ("image: [a]\nresolution: 0.05\n", "", r"site.yaml: image: expected a file name"),
        ("image: gone.pgm\nresolution: 0.05\n", "", r"site.yaml: image: image file not found: .*gone.pgm"),
        ("- 1\n", "", r"site.yaml: a map YAML must be a mapping"),
        ("image: [\n", "", r"site.yaml: YAML syntax error at line"),
    ],
)
def test_map_yaml_errors(tmp_path: Path, body: str, image: str, match: str) -> None:
    path = write_map_yaml(tmp_path, body, image)
    with pytest.raises(WorldError, match=match):
        load_floorplan(path)


def test_map_yaml_start_key(tmp_path: Path) -> None:
    """A map YAML's own ``start: [x, y, yaw_deg]`` is the world's start; a bad one is a one-line error."""
    base = "resolution: 0.05\norigin: [-2.0, -1.0, 0.0]\n"
    found = load_floorplan(write_map_yaml(tmp_path, base)).start_xyz_yaw
    assert found is not None
    given = load_floorplan(write_map_yaml(tmp_path, base + "start: [-1.5, -0.6, 90]\n")).start_xyz_yaw
    assert given == pytest.approx((-1.5, -0.6, found[2], math.pi / 2))
    assert given[:2] != pytest.approx(found[:2])
    with pytest.raises(WorldError, match=r"start: expected \[x, y, yaw_deg\]"):
        load_floorplan(write_map_yaml(tmp_path, base + "start: [1, 2]\n"))
