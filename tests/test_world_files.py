"""World YAML files: round trips, shape shorthands, every error path; and resolve_world."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hoverfly.world.builtin import BUILTIN_WORLDS, builtin_world
from hoverfly.world.files import load_world_file, save_world_file, world_from_dict, world_to_dict
from hoverfly.world.model import Prism, World, WorldError
from hoverfly.world.resolve import resolve_world

EXAMPLE = """\
name: my_world
description: two rooms and a desk
floor_z_m: 0.0
ceiling_z_m: 3.0
start: [1.0, 1.0, 1.0, 90.0]
prisms:
  - kind: wall
    name: north
    footprint: [[0, 4], [6, 4], [6, 4.2], [0, 4.2]]
    z: [0, 3]
  - kind: desk
    box: [1.0, 2.0, 2.6, 2.8]
    z: [0.72, 0.75]
  - kind: wall
    segment: [0, 0, 6, 0]
    thickness_m: 0.1
    z: [0.0, 3.0]
  - kind: column
    circle: [3, 2, 0.3]
    sides: 12
    z: [0, 3]
"""


def write(tmp_path: Path, text: str, name: str = "w.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def assert_same_world(a: World, b: World) -> None:
    assert (a.name, a.description, a.floor_z_m, a.ceiling_z_m) == (b.name, b.description, b.floor_z_m, b.ceiling_z_m)
    if a.start_xyz_yaw is None:
        assert b.start_xyz_yaw is None
    else:
        assert b.start_xyz_yaw == pytest.approx(a.start_xyz_yaw, abs=1e-12)
    assert len(a.prisms) == len(b.prisms)
    for p, q in zip(a.prisms, b.prisms, strict=True):
        assert (p.kind, p.name) == (q.kind, q.name)
        assert np.allclose(p.footprint_xy_m, q.footprint_xy_m, atol=1e-12, rtol=0)
        assert (p.z_min_m, p.z_max_m) == pytest.approx((q.z_min_m, q.z_max_m), abs=1e-12)


def test_example_loads_with_each_shape(tmp_path: Path) -> None:
    w = load_world_file(write(tmp_path, EXAMPLE))
    assert w.name == "my_world" and w.description == "two rooms and a desk"
    assert w.start_xyz_yaw == pytest.approx((1.0, 1.0, 1.0, math.pi / 2))
    assert w.source == str(tmp_path / "w.yaml")
    wall, desk, seg, col = w.prisms
    assert wall.name == "north" and wall.footprint_xy_m.shape == (4, 2)
    assert np.allclose(desk.footprint_xy_m, Prism.box(1.0, 2.0, 2.6, 2.8, 0, 1).footprint_xy_m)
    assert (desk.kind, desk.z_min_m, desk.z_max_m) == ("desk", 0.72, 0.75)
    assert np.allclose(seg.footprint_xy_m.min(axis=0), [0.0, -0.05]) and np.allclose(
        seg.footprint_xy_m.max(axis=0), [6.0, 0.05]
    )
    assert col.kind == "column" and col.footprint_xy_m.shape == (12, 2)
    assert np.allclose(np.hypot(*(col.footprint_xy_m - [3, 2]).T), 0.3)


def test_docs_example_loads(tmp_path: Path) -> None:
    """The full example in docs/worlds.md is a valid world file."""
    doc = (Path(__file__).resolve().parents[1] / "docs" / "worlds.md").read_text()
    block = doc.split("Full example:")[1].split("```yaml\n")[1].split("```")[0]
    w = load_world_file(write(tmp_path, block, "two_rooms.yaml"))
    assert (w.name, len(w.prisms)) == ("two_rooms", 9)
    assert {p.kind for p in w.prisms} == {"wall", "desk", "column", "planter"}
    assert w.start_xyz_yaw == (2.0, 2.0, 1.0, 0.0)


def test_defaults(tmp_path: Path) -> None:
    w = load_world_file(write(tmp_path, "prisms:\n  - box: [0, 0, 1, 1]\n    z: [0, 1]\n", "plain.yaml"))
    assert (w.name, w.floor_z_m, w.ceiling_z_m, w.start_xyz_yaw, w.description) == ("plain", 0.0, 3.0, None, "")
    assert (w.prisms[0].kind, w.prisms[0].name) == ("wall", "")
    empty = load_world_file(write(tmp_path, "prisms: []\n", "empty.yaml"))
    assert empty.prisms == ()


@pytest.mark.parametrize("name", list(BUILTIN_WORLDS))
def test_round_trip_builtins(tmp_path: Path, name: str) -> None:
    w = builtin_world(name)
    path = save_world_file(w, tmp_path / "sub" / f"{name}.yaml")
    assert path.read_text().startswith("# hoverfly world file")
    assert_same_world(w, load_world_file(path))


def test_round_trip_odd_values(tmp_path: Path) -> None:
    tri = Prism(np.array([[0.1, 0.2], [1 / 3, 0.0], [0.7, 2 / 7]]), -0.25, 1e-3, "odd kind: yes", "tri #1")
    w = World("odd", (tri,), -0.5, 2.0, (0.1, 0.2, 0.3, -2.5), "text with: colon")
    assert_same_world(w, load_world_file(save_world_file(w, tmp_path / "odd.yaml")))
    assert world_from_dict(world_to_dict(w)).prisms[0].name == "tri #1"


PRISM_ERRORS = [
    ("- box: [0, 0, 1, 1]\n  z: [0.7, 0.5]", r"prisms\[0\]: z: z_max \(0.5\) must be > z_min \(0.7\)"),
    ("- name: desk\n  box: [0, 0, 1, 1]\n  z: [0.7, 0.5]", r"prisms\[0\] 'desk': z: z_max \(0.5\) must be > z_min"),
    ("- box: [0, 0, 1, 1]", r"prisms\[0\]: missing required key 'z'"),
    ("- box: [0, 0, 1, 1]\n  z: [0, 1]\n  colour: red", r"prisms\[0\]: unknown key 'colour'; allowed: kind, name, z"),
    ("- z: [0, 1]", r"prisms\[0\]: expected exactly one shape key of footprint, box, segment, circle; got none"),
    ("- z: [0, 1]\n  box: [0, 0, 1, 1]\n  circle: [0, 0, 1]", r"exactly one shape key .*; got box, circle"),
    ("- z: [0, 1]\n  footprint: [0, 0, 1, 1]", r"prisms\[0\]: footprint: expected a list of \[x, y\] pairs"),
    ("- z: [0, 1]\n  footprint: [[0, 0], [1, 1]]", r"footprint: expected at least 3 \[x, y\] pairs, got 2"),
    ("- z: [0, 1]\n  footprint: [[0, 0], [1, a], [0, 1]]", r"prisms\[0\]: footprint\[1\]: expected a number, got 'a'"),
    ("- z: [0, 1]\n  footprint: [[0, 0], [1, 1], [2, 2]]", r"prisms\[0\]: footprint: prism 'wall': .*zero area"),
    ("- z: [0, 1]\n  box: [0, 0, 1]", r"prisms\[0\]: box: expected \[x_min, y_min, x_max, y_max\], got \[0, 0, 1\]"),
    ("- z: [0, 1]\n  box: [1, 0, 0, 1]", r"box: need x_max > x_min and y_max > y_min"),
    ("- z: [0, 1]\n  segment: [0, 0, 1, 0]", r"segment: missing required key 'thickness_m'"),
    ("- z: [0, 1]\n  segment: [0, 0, 1, 0]\n  thickness_m: 0", r"thickness_m \(0.0\) must be > 0"),
    ("- z: [0, 1]\n  segment: [1, 1, 1, 1]\n  thickness_m: 0.1", r"segment: the two end points are equal"),
    ("- z: [0, 1]\n  box: [0, 0, 1, 1]\n  thickness_m: 0.1", r"thickness_m: only allowed with segment, not with box"),
    ("- z: [0, 1]\n  circle: [0, 0, -1]", r"circle: radius \(-1.0\) must be > 0"),
    ("- z: [0, 1]\n  circle: [0, 0, 1]\n  sides: 2", r"sides: expected an integer >= 3, got 2"),
    ("- z: [0, 1]\n  box: [0, 0, 1, 1]\n  sides: 8", r"sides: only allowed with circle, not with box"),
    ("- z: [0, high]\n  box: [0, 0, 1, 1]", r"prisms\[0\]: z: expected a number, got 'high'"),
    ("- z: [0, 1e-3]\n  box: [0, 0, 1, 1]", r"z: expected a number, got '1e-3' \(read as text"),
    ("- z: [0, .inf]\n  box: [0, 0, 1, 1]", r"z: expected a finite number, got inf"),
    ("- z: [0, true]\n  box: [0, 0, 1, 1]", r"z: expected a number, got True"),
    ("- z: 3\n  box: [0, 0, 1, 1]", r"prisms\[0\]: z: expected \[z_min, z_max\], got 3"),
    ("- z: [0, 1]\n  box: [0, 0, 1, 1]\n  kind: 5", r"prisms\[0\]: kind: expected a string, got 5"),
    ("- z: [0, 1]\n  box: [0, 0, 1, 1]\n  name: [a]", r"prisms\[0\]: name: expected a string, got \['a'\]"),
    ("- just a string", r"prisms\[0\]: expected a mapping with keys kind, name, z"),
]


@pytest.mark.parametrize(("entries", "match"), PRISM_ERRORS)
def test_bad_prism_entries(tmp_path: Path, entries: str, match: str) -> None:
    text = "prisms:\n" + textwrap.indent(entries, "  ") + "\n"
    path = write(tmp_path, text)
    with pytest.raises(WorldError, match=match) as info:
        load_world_file(path)
    assert str(info.value).startswith(str(path))


def test_error_names_the_right_entry(tmp_path: Path) -> None:
    ok = "  - box: [0, 0, 1, 1]\n    z: [0, 1]\n"
    text = "prisms:\n" + ok * 3 + "  - name: shelf_3\n    box: [0, 0, 1, 1]\n    z: [0.7, 0.5]\n"
    with pytest.raises(WorldError, match=r"w.yaml: prisms\[3\] 'shelf_3': z: z_max \(0.5\) must be > z_min \(0.7\)"):
        load_world_file(write(tmp_path, text))


TOP_ERRORS = [
    ("", r"top level must be a mapping .*; got an empty file"),
    ("- a\n- b\n", r"top level must be a mapping with keys name, description, floor_z_m, .*; got a list"),
    ("name: x\n", r"missing required key 'prisms'"),
    ("prisms: []\nwalls: []\n", r"unknown key 'walls'; allowed: name, description"),
    ("prisms: {a: 1}\n", r"prisms: expected a list of prisms"),
    ("prisms: []\nceiling_z_m: 1.0\nfloor_z_m: 2.0\n", r"ceiling_z_m \(1.0\) must be > floor_z_m \(2.0\)"),
    ("prisms: []\nfloor_z_m: low\n", r"floor_z_m: expected a number, got 'low'"),
    ("prisms: []\nstart: [1, 2, 3]\n", r"start: expected \[x, y, z, yaw_deg\], got \[1, 2, 3\]"),
    ("prisms: []\nstart: [1, 2, 5, 0]\n", r"start: z \(5.0\) must lie between floor_z_m \(0.0\) and ceiling_z_m"),
    ("prisms: []\nname: 7\n", r"name: expected a string, got 7"),
    ("prisms: []\ndescription: [x]\n", r"description: expected a string"),
    ("prisms: [\n  - box: [0, 0\n", r"YAML syntax error at line \d+, column \d+"),
    ("name: a\n  bad: indent\nprisms: []\n", r"YAML syntax error at line 2"),
]


@pytest.mark.parametrize(("text", "match"), TOP_ERRORS)
def test_bad_top_level(tmp_path: Path, text: str, match: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(WorldError, match=match) as info:
        load_world_file(path)
    assert str(info.value).startswith(str(path))


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"nope.yaml: world file not found"):
        load_world_file(tmp_path / "nope.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00bad")
    with pytest.raises(WorldError, match=r"bin.yaml: cannot read world file"):
        load_world_file(tmp_path / "bin.yaml")


# ---------------------------------------------------------------- resolve_world


def test_resolve_builtin_and_world_file(tmp_path: Path) -> None:
    assert resolve_world("lab").name == "lab"
    path = write(tmp_path, EXAMPLE)
    assert resolve_world(str(path)).name == "my_world"
    assert resolve_world(path).name == "my_world"


def test_resolve_unknown(tmp_path: Path) -> None:
    with pytest.raises(WorldError, match=r"unknown world 'attic': not a built-in world \(room, lobby, lab, hallways\)"):
        resolve_world("attic")
    (tmp_path / "w.txt").write_text("x")
    with pytest.raises(WorldError, match=r"w.txt: unsupported world file type '.txt'; expected a built-in name"):
        resolve_world(str(tmp_path / "w.txt"))
    with pytest.raises(WorldError, match=r"neither a world file \(a mapping with 'prisms'\) nor a map_server YAML"):
        resolve_world(str(write(tmp_path, "name: x\n")))
    with pytest.raises(WorldError, match=r"YAML syntax error at line"):
        resolve_world(str(write(tmp_path, "prisms: [\n")))
