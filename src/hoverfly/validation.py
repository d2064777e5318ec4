"""One validation mechanism for every config dataclass.

Each component config checks its fields in ``__post_init__`` with these helpers, which
raise :class:`ConfigError` naming the class and the field; :func:`hoverfly.config.from_dict`
adds the file and the section path in front when a config comes from YAML.
"""

from __future__ import annotations

import enum
import math
import typing
from typing import Any


class ConfigError(ValueError):
    """A configuration value that is missing, of the wrong type, or out of range."""


def check_number(
    cls_name: str, name: str, value: float, lo: float | None = None, hi: float | None = None, lo_open: bool = False
) -> None:
    """``value`` a finite number in [lo, hi] (``lo_open``: (lo, hi])."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ConfigError(f"{cls_name}.{name}: expected a finite number, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        raise ConfigError(f"{cls_name}.{name} = {value}: must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{cls_name}.{name} = {value}: must be <= {hi}")


def check_int(cls_name: str, name: str, value: int, lo: int, hi: int) -> None:
    """``value`` an integer (not a bool) in [lo, hi]."""
    if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: must be an integer in [{lo}, {hi}]")


def check_bool(cls_name: str, name: str, value: bool) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{cls_name}.{name} = {value!r}: must be true or false")


def check_choice(cls_name: str, name: str, value: Any, allowed: tuple[Any, ...]) -> None:
    """``value`` one of ``allowed`` (the values of a ``Literal`` or an ``Enum``)."""
    if value not in allowed:
        raise ConfigError(f"{cls_name}.{name} = {value!r}: must be one of {list(allowed)}")


def choices(hint: Any) -> tuple[Any, ...] | None:
    """The allowed values of a ``Literal[...]`` or ``Enum`` type hint (None for other hints)."""
    if typing.get_origin(hint) is typing.Literal:
        return tuple(typing.get_args(hint))
    if isinstance(hint, type) and issubclass(hint, enum.Enum):
        return tuple(m.value for m in hint)
    return None


def check_literals(obj: Any) -> None:
    """Check every ``Literal``-typed field of a config dataclass against its allowed values."""
    import dataclasses

    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        allowed = choices(hints[f.name])
        if allowed is not None and not isinstance(hints[f.name], type):
            check_choice(type(obj).__name__, f.name, getattr(obj, f.name), allowed)
