"""``hoverfly campaign``: run a campaign spec, or summarise a campaign folder again."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

HELP = """Run every job of a campaign SPEC.yaml not yet done under --out, then summarise.

`hoverfly campaign summarize DIR` writes DIR/summary/ again.  The spec format: see
hoverfly/campaign/spec.py or the README.  Exit code: 0 all jobs done, 1 some failed (they run
again on the next call), 2 a bad spec or folder, 130/143 stopped by SIGINT/SIGTERM."""


def campaign(
    spec: Annotated[str, typer.Argument(help="The campaign spec (YAML), or `summarize`.", metavar="SPEC.yaml")],
    folder: Annotated[Path | None, typer.Argument(help="With `summarize`: the campaign folder.", metavar="DIR")] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Campaign folder (default runs/<spec name>); rerun to resume.")
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", help="Jobs at a time (default 1; with --ray, the cluster's CPUs)."),
    ] = None,
    ray: Annotated[
        str | None,
        typer.Option(
            "--ray",
            help="Run on Ray: auto (the cluster of `ray start`), an address (HOST:6379, ray://HOST:10001) "
            "or local (a private instance on this machine).",
        ),
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="List the jobs and whether each is done; run none.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress line.")] = False,
) -> None:
    from hoverfly.campaign import CampaignError, SpecError, load_spec, run_campaign, summarize

    def fail(msg: str) -> None:
        typer.echo(f"hoverfly: error: {msg}", err=True)
        raise typer.Exit(2)

    try:
        if spec == "summarize":
            if folder is None:
                fail("campaign summarize: give the campaign folder (hoverfly campaign summarize DIR)")
            assert folder is not None
            typer.echo(f"wrote {summarize(folder)}")
            return
        if folder is not None:
            fail(f"campaign {spec}: unexpected argument {str(folder)!r} (the folder goes after --out)")
        s = load_spec(spec)
        target = out if out is not None else Path("runs") / Path(spec).stem
        if dry_run:
            _dry_run(s, target)
            return
        result = run_campaign(s, target, jobs=jobs, ray=ray, quiet=quiet)
    except (SpecError, CampaignError) as e:
        fail(str(e))
        return
    raise typer.Exit(result.exit_code)


def _dry_run(spec: object, out: Path) -> None:
    from hoverfly.campaign import CampaignSpec, expand_jobs
    from hoverfly.campaign.runner import job_done

    assert isinstance(spec, CampaignSpec)
    todo = 0
    for job in expand_jobs(spec):
        done = job_done(job, out / job.name)
        todo += not done
        typer.echo(f"{'done   ' if done else 'to run '} {out / job.name}")
    print(f"{todo} to run", file=sys.stderr)


def register(app: typer.Typer) -> None:
    """Add ``campaign`` to the ``hoverfly`` command."""
    app.command("campaign", help=HELP)(campaign)
