"""Constructor-argument handling shared by the tasks."""

from __future__ import annotations


def check_counts(owner: str, **counts: object) -> None:
    """Raise ``ValueError`` naming ``owner`` and the argument unless every value is an integer >= 1."""
    for name, value in counts.items():
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{owner}: {name} must be an integer >= 1, got {value!r}")
