"""Argument checks shared by the models and tasks: one error text for each kind of bad value."""

from __future__ import annotations


def check_counts(owner: str, **counts: object) -> None:
    """Raise ``ValueError`` naming ``owner`` and the argument unless every value is an integer >= 1."""
    for name, value in counts.items():
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{owner}: {name} must be an integer >= 1, got {value!r}")


def check_positive(owner: str, **values: float) -> None:
    """Raise ``ValueError`` naming ``owner`` and the argument unless every value is > 0."""
    for name, v in values.items():
        if not v > 0:
            raise ValueError(f"{owner}: {name} must be > 0, got {v}")
