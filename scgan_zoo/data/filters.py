"""Which samples a training stream reads: `SampleFilter`, applied to raw shard samples as they are read.

A dataset in the Argoverse 2 challenge's layout (``data av2 --targets focal|scored``) holds one sample per
focal (or scored) track of every scenario, of any type and with its future only where the file has one
(`scgan_zoo.data.samples`). A model still trains on observed futures of the types it is meant for: the
datamodule's ``train_require_future`` / ``train_object_types`` build this filter for the train split.

The filter reads only a sample's ``future_valid.npy`` and ``meta.json`` (a few hundred bytes), before the
shuffle buffer and the resumption skip, so that a resumed run skips exactly the samples it had used. A
sample whose members are unreadable is kept: decoding then names it as corrupt.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SampleFilter:
    """Keep a raw sample when its whole future is observed (``require_future``) and its ``meta.object_type`` is
    one of ``object_types`` (None: any type). Picklable, for the loader's worker processes."""

    require_future: bool = True
    object_types: tuple[str, ...] | None = None

    @property
    def active(self) -> bool:
        """Whether the filter can drop anything."""
        return self.require_future or self.object_types is not None

    def describe(self) -> str:
        parts = ["whole future observed"] if self.require_future else []
        if self.object_types is not None:
            parts.append(f"object_type in {list(self.object_types)}")
        return " and ".join(parts) or "every sample"

    def __call__(self, raw: Mapping[str, Any]) -> bool:
        try:
            if self.require_future:
                valid = np.load(io.BytesIO(raw["future_valid.npy"]), allow_pickle=False)
                if not np.asarray(valid, dtype=bool).all():
                    return False
            if self.object_types is not None:
                return json.loads(raw["meta.json"]).get("object_type") in self.object_types
        except (KeyError, ValueError, OSError, EOFError, UnicodeDecodeError):
            return True  # corrupt: kept, so that decoding reports it
        return True
