"""Campaigns: many runs of one pipeline over axes (worlds or logs, seeds, strategies, settings), one command.

``spec`` reads and checks a campaign spec, ``jobs`` expands it into run folders, ``runner`` runs the
jobs not yet done on an executor (``executors``: local processes or a Ray cluster), ``summary``
writes the tables, paired comparisons and box plots (``stats`` holds the statistics).  The CLI is
``hoverfly campaign SPEC.yaml --out DIR`` (``campaign/cli.py``).
"""

from __future__ import annotations

from hoverfly.campaign.executors import CampaignError
from hoverfly.campaign.jobs import Job, expand_jobs
from hoverfly.campaign.runner import CampaignResult, run_campaign
from hoverfly.campaign.spec import CampaignSpec, SpecError, load_spec, spec_from_dict
from hoverfly.campaign.summary import RunResult, load_results, summarize

__all__ = [
    "CampaignError",
    "CampaignResult",
    "CampaignSpec",
    "Job",
    "RunResult",
    "SpecError",
    "expand_jobs",
    "load_results",
    "load_spec",
    "run_campaign",
    "spec_from_dict",
    "summarize",
]
