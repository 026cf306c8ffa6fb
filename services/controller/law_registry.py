"""The control laws by name: :data:`LAW_NAMES` and :func:`make_law`.

The thesis's laws (laws.LAWS, section 3.6), ``fov`` (laws.FovLaw) and ``hold``
(hold.py, which builds on laws.py): this module imports both, so that neither imports
the other back.
"""
from __future__ import annotations

from services.controller.hold import HoldLaw
from services.controller.laws import DEFAULT_GAINS, DESIRED_RANGE_M, LAWS, FovLaw, Gains, StatelessLaw

LAW_NAMES = (*LAWS, "fov", "hold")


def make_law(name: str, gains: Gains = DEFAULT_GAINS, desired_range_m: float = DESIRED_RANGE_M) -> StatelessLaw:
    """The law called ``name`` (one of :data:`LAW_NAMES`) as a callable; ValueError otherwise."""
    if name in LAWS:
        return StatelessLaw(name, gains, desired_range_m)
    if name == "fov":
        return FovLaw(name, gains, desired_range_m)
    if name == "hold":
        return HoldLaw(name, gains, desired_range_m)
    raise ValueError(f"unknown control law {name!r}; choose from {', '.join(LAW_NAMES)}")
