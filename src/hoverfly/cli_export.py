"""``hoverfly export``: a finished run folder in other formats (today MCAP, for Foxglove)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def export(
    run: Annotated[Path, typer.Argument(help="A run folder (any command's --out).")],
    mcap: Annotated[bool, typer.Option("--mcap", help="Write an MCAP file (Foxglove, ros2 bag, rosbags).")] = False,
    out: Annotated[Path | None, typer.Option("--out", help="File to write (default RUN/run.mcap).")] = None,
) -> None:
    """Export a run folder: its scans, estimated trajectory and tf, map, plans and frontiers as MCAP."""
    from hoverfly.pipelines.export import export_mcap

    if not mcap:
        typer.echo("hoverfly: error: choose a format: --mcap", err=True)
        raise typer.Exit(2)
    try:
        path, counts = export_mcap(run, out)
    except (FileNotFoundError, ValueError) as e:
        typer.echo(f"hoverfly: error: {e}", err=True)
        raise typer.Exit(2) from None
    typer.echo(", ".join(f"{t}: {n}" for t, n in sorted(counts.items())))
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add ``export`` to the ``hoverfly`` command."""
    app.command()(export)
