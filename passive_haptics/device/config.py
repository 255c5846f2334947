"""Checking plain configuration values (what ``tomllib`` gives) with errors that name the key.

Shared by the device parameters, the scripted operator and the wall scenes:
a node turns a ``ConfigError`` into a start-up error such as
``walls[1].radius_m: expected a number > 0, got -1``.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Mapping

from passive_haptics.errors import KeyedError


class ConfigError(KeyedError):
    """A bad configuration value; ``key`` names it (``link_masses_kg[1]``, ``walls[0].normal``)."""


class DeviceConfigError(ConfigError):
    """A bad device or operator parameter."""


def check_number(value: Any, key: str, *, minimum: float | None = None, strict: bool = False,
                 error: type[ConfigError] = DeviceConfigError) -> float:
    """``value`` as a finite float, ≥ ``minimum`` (> if ``strict``); else ``error`` naming ``key``."""
    bound = "" if minimum is None else f" {'>' if strict else '≥'} {minimum:g}"
    try:
        finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an int beyond float range (10**400)
        finite = False
    if not finite:
        raise error(key, f"expected a finite number{bound}, got {value!r:.80}")
    value = float(value)
    if minimum is not None and (value < minimum or (strict and value == minimum)):
        raise error(key, f"expected a number{bound}, got {value:g}")
    return value


def check_point(value: Any, key: str, error: type[ConfigError] = DeviceConfigError) -> tuple[float, float]:
    """A point or vector [x, y] of two finite numbers."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__") or len(value) != 2:
        raise error(key, f"expected [x, y] (two numbers), got {value!r}")
    return check_number(value[0], f"{key}[0]", error=error), check_number(value[1], f"{key}[1]", error=error)


def check_keys(table: Mapping, allowed: Iterable[str], key: str, what: str,
               error: type[ConfigError] = DeviceConfigError) -> None:
    """Reject keys of ``table`` not in ``allowed``; ``key`` is the table's own prefix (``walls[1].``)."""
    allowed = list(allowed)
    for name in table:
        if name not in allowed:
            raise error(f"{key}{name}", f"unknown {what}; expected one of {', '.join(allowed)}")
