"""Floor plans of real buildings from the shared real logs (issue 23): map_server PNG + YAML worlds.

Each GMapping-corrected CARMEN log's scans at its corrected poses make an occupancy map; it is
cleaned and closed (:mod:`hoverfly.world.logplan`) and written as ``OUT/<log>.yaml`` + ``.png``, a
world that ``--world`` takes.  The logs' frames are kept, so ``--start 0,0`` is near the log's start.

Run:
  .venv/bin/python benchmarks/real_floorplans.py --out plans/real            # intel aces fhw orebro freiburg-101
  .venv/bin/python benchmarks/real_floorplans.py --logs intel --out plans/real --picture
  hoverfly explore --world plans/real/intel.yaml --seed 1 --max-duration 1200
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from hoverfly.io.logs import load_scan_log
from hoverfly.world.generate import check_building
from hoverfly.world.logplan import plan_from_scans, write_plan
from hoverfly.world.resolve import resolve_world

DATA = Path(os.environ.get("HOVERFLY_REAL_DATA", "/work/shared/data/real")) / "carmen_corrected"
DEFAULT_LOGS = ("intel", "aces", "fhw", "orebro", "freiburg-101")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--logs", nargs="+", default=list(DEFAULT_LOGS), help="log names (<name>-corrected.log.gz)")
    ap.add_argument("--out", type=Path, default=Path("plans/real"))
    ap.add_argument("--resolution", type=float, default=0.05, help="metres per pixel")
    ap.add_argument("--picture", action="store_true", help="also draw each world (hoverfly world show)")
    a = ap.parse_args()
    print("| log | scans | plan (px) | free (m^2) | specks removed | holes filled | PNG (KB) | prisms | closed |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for name in a.logs:
        path = DATA / f"{name}-corrected.log.gz"
        if not path.is_file():
            print(f"{name}: {path} not found, skipped", file=sys.stderr)
            continue
        t0 = time.perf_counter()
        log = load_scan_log(path)
        assert log.reference_xyt is not None
        plan = plan_from_scans(log.scans, log.reference_xyt, resolution_m=a.resolution)
        yaml_path, png_path = write_plan(plan, a.out / f"{name}.yaml")
        world = resolve_world(yaml_path)  # starts at the log's first pose (the YAML's start)
        check = check_building(world)
        if a.picture:
            from hoverfly.viz.world_plot import save_world_png

            save_world_png(world, a.out / f"{name}_world.png")
        ny, nx = plan.occupied.shape
        print(
            f"| {name} | {len(log.scans)} | {nx} x {ny} | {plan.free_m2:.0f} | {plan.specks_removed} | "
            f"{plan.holes_filled} | {png_path.stat().st_size / 1024:.0f} | {len(world.prisms)} | {check.closed} |"
            f"  ({time.perf_counter() - t0:.1f} s)",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
