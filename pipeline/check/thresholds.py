"""How much evidence a finding needs, per kind: set above the false alarms measured on
correct maps (`make check-matrix`, the `correct` rows; README).

The false alarms differ by kind. A door that the robot passes while it is closed looks
like a wall, so "every pass saw a wall" at a door is what a correct map shows now and
then (2-3 readings of a wall gave up to 7.1 bits in 96 correct-map runs); an opening seen
where the map has a wall, a passage, a heading or a bound needs the sensors to err at
the same place pass after pass, and scored at most 0.8 bits on the same runs.
"""

from __future__ import annotations

__all__ = ["KIND_THRESHOLD_BITS", "THRESHOLD_BITS", "describe_threshold", "needs_bits"]

THRESHOLD_BITS = 5.0
"""Evidence a finding needs (a likelihood ratio of 32), where its kind has no other."""

KIND_THRESHOLD_BITS = {"extra_opening": 8.0}
"""Kinds whose false alarms on correct maps reach higher: a closed door seen as a wall."""


def needs_bits(kind: str, threshold_bits: float | None = None) -> float:
    """The evidence a finding of `kind` needs: `threshold_bits` where the user gave one,
    else the calibrated threshold of its kind."""
    if threshold_bits is not None:
        return threshold_bits
    return KIND_THRESHOLD_BITS.get(kind, THRESHOLD_BITS)


def describe_threshold(threshold_bits: float | None) -> str:
    """The threshold in words, for the printed table."""
    if threshold_bits is not None:
        return f"{threshold_bits:g} bits"
    others = ", ".join(f"{bits:g} for {kind}" for kind, bits in KIND_THRESHOLD_BITS.items())
    return f"{THRESHOLD_BITS:g} bits ({others})"
