"""`SampleFilter`: which raw shard samples a training stream keeps (by observed future and object type)."""

from __future__ import annotations

import io
import json
import pickle

import numpy as np

from scgan_zoo.data.filters import SampleFilter


def _raw(future_valid: list[bool], object_type: str) -> dict:
    buf = io.BytesIO()
    np.save(buf, np.array(future_valid, dtype=bool))
    return {"__key__": "k", "future_valid.npy": buf.getvalue(), "meta.json": json.dumps({"object_type": object_type}).encode()}


def test_keeps_whole_futures_of_the_wanted_types() -> None:
    full, part, none = _raw([True] * 3, "vehicle"), _raw([True, False, True], "vehicle"), _raw([False] * 3, "bus")
    cyclist = _raw([True] * 3, "cyclist")
    f = SampleFilter(require_future=True, object_types=("vehicle", "bus"))
    assert [f(s) for s in (full, part, none, cyclist)] == [True, False, False, False]
    assert [SampleFilter(require_future=False, object_types=("bus",))(s) for s in (full, none)] == [False, True]
    assert all(SampleFilter(require_future=False)(s) for s in (full, part, none, cyclist))
    assert not SampleFilter(require_future=False).active and f.active
    assert f.describe() == "whole future observed and object_type in ['vehicle', 'bus']"
    assert pickle.loads(pickle.dumps(f)) == f  # the loader's workers get a copy


def test_unreadable_members_are_kept_for_decoding_to_report() -> None:
    f = SampleFilter(require_future=True, object_types=("vehicle",))
    assert f({"__key__": "k", "future_valid.npy": b"garbage", "meta.json": b"{}"})
    assert f({"__key__": "k"})
