"""A spec's jobs: the cartesian product of its axes, each one run folder named by its parameters.

A job's name joins its axis values in the spec's order with ``_``: labels as written (world,
log, strategy, preset, setting names), ``s<seed>`` zero-padded to the widest seed, and
``<field>-<value>`` for a dotted-key axis (``particles-60``).  Characters other than letters,
digits and ``.+-`` become ``-``; a name that two jobs would share gets a hash of the job's
parameters.  Names depend only on the spec, so a rerun finds its folders again.

A job's ``fingerprint`` hashes its effective configuration (defaults, preset, overrides): a
folder whose fingerprint differs was run with another configuration and is never taken as this
job's result.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from hoverfly.campaign.spec import Axis, AxisValue, CampaignSpec, SpecError
from hoverfly.validation import ConfigError


@dataclass(frozen=True)
class Job:
    """One run of the campaign: ``params`` maps each axis column to the value's label (what tables show),
    ``seed`` the run's seed (None without a seeds axis); the config is ``preset`` with ``overrides`` (dotted
    keys) over it."""

    name: str
    params: Mapping[str, str]
    seed: int | None
    pipeline: str
    preset: str | None
    overrides: Mapping[str, Any]
    fingerprint: str

    def payload(self) -> dict[str, Any]:
        """What ``job.json`` holds and a worker needs to run the job (JSON-safe)."""
        return {
            "name": self.name,
            "params": dict(self.params),
            "seed": self.seed,
            "pipeline": self.pipeline,
            "preset": self.preset,
            "overrides": dict(self.overrides),
            "fingerprint": self.fingerprint,
        }


def _safe(part: str) -> str:
    s = re.sub(r"[^A-Za-z0-9.+-]", "-", part).lstrip(".")
    return s or "-"


def _part(axis: Axis, value: AxisValue, seed_width: int) -> str:
    if axis.is_seed:
        return f"s{value.seed:0{seed_width}d}"
    if "." in axis.name:
        return _safe(f"{axis.column.split('.')[-1]}-{value.label}")
    return _safe(value.label)


def fingerprint(preset: str | None, overrides: Mapping[str, Any]) -> str:
    """A short hash of the effective configuration built from ``preset`` and ``overrides``."""
    from hoverfly.config import build_config, to_dict

    text = json.dumps(to_dict(build_config(preset, (), dict(overrides))), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def expand_jobs(spec: CampaignSpec) -> list[Job]:
    """The jobs of ``spec`` in the order of the product (the last axis fastest); a :class:`SpecError` names a
    job whose configuration does not build."""
    seeds = [v.seed for a in spec.axes if a.is_seed for v in a.values if v.seed is not None]
    width = len(str(max(seeds))) if seeds else 1
    combos = list(itertools.product(*(a.values for a in spec.axes)))
    names = ["_".join(_part(a, v, width) for a, v in zip(spec.axes, combo, strict=True)) or "run" for combo in combos]
    jobs = []
    for name, combo in zip(names, combos, strict=True):
        overrides: dict[str, Any] = dict(spec.overrides)
        for v in combo:
            overrides.update(v.overrides)
        overrides["run.command"] = spec.pipeline
        by_axis = dict(zip((a.name for a in spec.axes), combo, strict=True))
        preset = by_axis["presets"].preset if "presets" in by_axis else spec.preset
        seed = by_axis["seeds"].seed if "seeds" in by_axis else None
        params = {a.column: v.label for a, v in zip(spec.axes, combo, strict=True)}
        if names.count(name) > 1 or len(name) > 200:
            digest = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:8]
            name = f"{name[:180]}-{digest}"
        try:
            fp = fingerprint(preset, overrides)
        except ConfigError as e:
            raise SpecError(f"{spec.source}: job {name}: {str(e).removeprefix('command line: ')}") from None
        jobs.append(Job(name, params, seed, spec.pipeline, preset, overrides, fp))
    return jobs
