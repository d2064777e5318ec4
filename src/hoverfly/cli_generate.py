"""``hoverfly world generate KIND --seed N --out FILE.yaml``: a procedural building as a world file.

Kept apart from ``cli.py``, which registers it on its ``world`` sub-command with one call.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated, NoReturn

import typer


def register(world_app: typer.Typer, fail: Callable[[str], NoReturn]) -> None:
    """Add ``generate`` to the ``hoverfly world`` commands; ``fail`` prints an error and exits 2."""

    @world_app.command("generate")
    def world_generate(
        kind: Annotated[str, typer.Argument(help="office, lab, atrium or corridor.")],
        seed: Annotated[int, typer.Option("--seed", help="Same kind and seed, same building.")] = 1,
        out: Annotated[Path | None, typer.Option("--out", help="World YAML to write (default KIND-SEED.yaml).")] = None,
        picture: Annotated[Path | None, typer.Option("--picture", help="Also draw it from above (PNG).")] = None,
    ) -> None:
        """Generate a seeded procedural building (docs/worlds.md); fly it with --world FILE.yaml."""
        from hoverfly.world.files import save_world_file
        from hoverfly.world.generate import HELD_APART, check_building, generate_world
        from hoverfly.world.model import WorldError

        try:
            world = generate_world(kind, seed)
        except WorldError as e:
            fail(str(e))
        path = save_world_file(world, out or Path(f"{kind}-{seed}.yaml"))
        c = check_building(world)
        x0, y0, x1, y1 = world.bounds_xy_m()
        typer.echo(
            f"wrote {path}: {world.description}; {len(world.prisms)} prisms, {x1 - x0:.1f} x {y1 - y0:.1f} m, "
            f"{c.free_m2:.0f} m^2 free, {c.reachable_m2:.0f} m^2 reachable by the vehicle"
        )
        if (kind, seed) in HELD_APART:
            typer.echo(f"note: {kind} seed {seed} is in the held-apart set: report it, do not tune on it")
        if picture is not None:
            from hoverfly.viz.world_plot import save_world_png

            picture.parent.mkdir(parents=True, exist_ok=True)
            save_world_png(world, picture)
            typer.echo(f"wrote {picture}")
