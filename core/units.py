"""The unit of every telemetry column, declared once.

FMU columns take the unit the FMU declares (:mod:`quadcosim.fmu.variables`, the FMI unit
symbols: ``m``, ``m/s``, ``m/s2``, ``rad``, ``rad/s``, ``N``, ``N.m``); the controller's columns
follow the same symbols. ``1`` is dimensionless, ``text`` a column of names.
"""

from __future__ import annotations

import re

from quadcosim.fmu.variables import VARIABLES

#: columns whose unit is not an FMU variable's
_NAMED: dict[str, str] = {
    "t": "s",
    "U1": "N", "U2": "N", "U3": "N", "U4": "N.m",
    "mode": "text",
}  # fmt: skip

_PATTERNS: tuple[tuple[re.Pattern[str], str], ...] = (
    (re.compile(r"^omega_(cmd|applied)_\d+$"), "rad/s"),
    (re.compile(r"^(x|y|z)_(ref|est)$"), "m"),
    (re.compile(r"^v(x|y|z)_(ref|est)$"), "m/s"),
    (re.compile(r"^(phi|theta|psi)_(ref|est)$"), "rad"),
)

_FMU: dict[str, str] = {v.name: (v.unit or "1") for v in VARIABLES if v.causality in ("input", "output")}

UNKNOWN = "?"


def unit_of(column: str) -> str:
    """Unit of a telemetry column (``?`` for a column nobody declared).

    >>> unit_of("vz"), unit_of("U4"), unit_of("omega_applied_3"), unit_of("qw")
    ('m/s', 'N.m', 'rad/s', '1')
    """
    if column in _NAMED:
        return _NAMED[column]
    if column in _FMU:
        return _FMU[column]
    for pattern, unit in _PATTERNS:
        if pattern.match(column):
            return unit
    return UNKNOWN
