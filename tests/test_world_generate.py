"""Procedural buildings (world/generate.py) and floor plans from real logs (world/logplan.py), issue 23."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from hoverfly.world.files import load_world_file, save_world_file
from hoverfly.world.generate import (
    CORPUS,
    HELD_APART,
    KINDS,
    LOW_TOP_MAX_M,
    TALL_TOP_MIN_M,
    check_building,
    generate_world,
)
from hoverfly.world.model import WorldError
from hoverfly.world.resolve import resolve_world

REAL = Path("/work/shared/data/real/carmen_corrected/intel-corrected.log.gz")


def _footprints(world):  # type: ignore[no-untyped-def]
    return [(p.kind, p.name, p.footprint_xy_m.tobytes(), p.z_min_m, p.z_max_m) for p in world.prisms]


@pytest.mark.parametrize("kind", list(KINDS))
def test_a_seed_gives_the_same_building_and_another_seed_another(kind: str) -> None:
    a, b, c = generate_world(kind, 3), generate_world(kind, 3), generate_world(kind, 4)
    assert _footprints(a) == _footprints(b) and a.start_xyz_yaw == b.start_xyz_yaw
    assert _footprints(a) != _footprints(c)


@pytest.mark.parametrize(("kind", "seed"), [(k, s) for k in KINDS for s in (1, 2, 5)])
def test_buildings_are_closed_connected_and_start_clear(kind: str, seed: int) -> None:
    w = generate_world(kind, seed)
    c = check_building(w)
    assert c.closed, c
    assert c.components == 1, c  # every free cell at the flight height is 8-connected to the start
    assert c.start_clearance_m >= 0.6
    # The vehicle (0.28 m) reaches nearly all of it: nothing is shut off by a door too narrow to pass.
    assert c.reachable_m2 >= 0.95 * c.free_m2, c
    # No clutter ends between the vehicle's underside and the laser plane at the default 1 m flight.
    for p in w.prisms:
        if p.kind in ("wall", "core", "round_wall", "diagonal_wall", "column", "partition"):
            continue
        assert p.z_max_m <= LOW_TOP_MAX_M or p.z_max_m >= TALL_TOP_MIN_M, (p.kind, p.name, p.z_max_m)


def test_doors_are_narrow_and_shapes_are_varied() -> None:
    kinds = {p.kind for k in KINDS for p in generate_world(k, 1).prisms}
    assert {"round_wall", "diagonal_wall", "desk", "shelf", "column"} <= kinds
    # Door gaps in the interior walls are 0.7-0.9 m (the wider openings join corridors).
    from hoverfly.world import generate as g

    rng = np.random.default_rng([0, 1])
    b = g._Builder(rng, 24.0, 10.0, 3.0)
    g._office(b)
    widths = [d1 - d0 for w in b.walls for (d0, d1), src in zip(w.doors, w.sources, strict=True) if src is not None]
    assert widths and min(widths) >= g.DOOR_MIN_M - 1e-9 and max(widths) <= g.DOOR_MAX_M + 1e-9


def test_corpus_and_held_apart_sets_are_fixed_and_disjoint() -> None:
    assert len(CORPUS) == 26 and len(HELD_APART) == 12
    assert not set(CORPUS) & set(HELD_APART)


def test_a_generated_building_round_trips_through_its_world_file(tmp_path: Path) -> None:
    w = generate_world("lab", 2)
    p = save_world_file(w, tmp_path / "lab-2.yaml")
    back = resolve_world(p)
    assert len(back.prisms) == len(w.prisms) and back.start_xyz_yaw == pytest.approx(w.start_xyz_yaw)
    assert check_building(load_world_file(p)).ok


def test_bad_kind_and_seed_are_refused() -> None:
    with pytest.raises(WorldError, match="unknown building kind 'castle'; known: office, lab, atrium, corridor"):
        generate_world("castle", 1)
    with pytest.raises(WorldError, match="building seed -1: must be an integer >= 0"):
        generate_world("office", -1)


def test_world_generate_command_writes_a_world_file(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from hoverfly.cli import app

    out = tmp_path / "o.yaml"
    r = CliRunner().invoke(app, ["world", "generate", "office", "--seed", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert _footprints(resolve_world(out)) == _footprints(generate_world("office", 2))
    r = CliRunner().invoke(app, ["world", "generate", "castle"])
    assert r.exit_code == 2 and "unknown building kind" in r.output


@pytest.mark.skipif(not REAL.is_file(), reason=f"real log not found: {REAL} (see /work/shared/data/real/README.md)")
def test_a_floor_plan_from_a_real_log_loads_as_a_closed_world(tmp_path: Path) -> None:
    from hoverfly.io.logs import load_scan_log
    from hoverfly.world.logplan import plan_from_scans, write_plan

    log = load_scan_log(REAL)
    assert log.reference_xyt is not None
    n = 300  # the first 300 scans: the west part of the lab
    plan = plan_from_scans(log.scans[:n], log.reference_xyt[:n])
    yaml_path, png_path = write_plan(plan, tmp_path / "intel.yaml")
    assert png_path.stat().st_size < 200_000
    world = resolve_world(yaml_path)
    x, y, yaw = plan.start_xyt
    c = check_building(dataclasses.replace(world, start_xyz_yaw=(x, y, 1.0, yaw)))
    assert c.closed and c.free_m2 > 100.0, c


def test_a_generated_building_is_named_kind_seed_everywhere(tmp_path: Path) -> None:
    """``--world office-3`` is the building ``hoverfly world generate office --seed 3`` writes."""
    from hoverfly.world.resolve import GENERATED_NAME

    assert {GENERATED_NAME.match(f"{k}-1").group(1) for k in KINDS} == set(KINDS)  # type: ignore[union-attr]
    assert _footprints(resolve_world("lab-2")) == _footprints(generate_world("lab", 2))
    assert _footprints(resolve_world("lab-2")) != _footprints(resolve_world("lab-3"))
    with pytest.raises(WorldError, match="not a generated building"):
        resolve_world("kitchen-2")
