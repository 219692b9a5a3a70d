"""`Batch`: validation naming the field, conversions, slicing and what Lightning does with it."""

from __future__ import annotations

import dataclasses
import pickle

import pytest
import torch
from lightning.fabric.utilities.apply_func import move_data_to_device

from scgan_zoo.batch import Batch, BoundaryRefinement, DrivableRegions, shared_meta_value
from tests.conftest import TINY_FIELD, TINY_RASTER, random_batch, random_batch_dict


def test_from_dict_reads_the_geometries_and_groups_the_drivable_data() -> None:
    batch = random_batch(3)
    assert len(batch) == 3 and batch.raster_geometry == TINY_RASTER
    d = batch.drivable
    assert d.geometry == TINY_FIELD and d.refined and len(d.wkb) == 3
    assert d.dist.shape == (3, TINY_FIELD.height, TINY_FIELD.width)
    flat = random_batch_dict(3)
    back = batch.to_dict()
    assert set(back) == set(flat)
    for k, v in flat.items():
        assert torch.equal(back[k], v) if torch.is_tensor(v) else back[k] == v, k


def test_future_valid_defaults_to_observed_and_masks_become_bool() -> None:
    b = Batch(future=torch.zeros(2, 8, 2), history=torch.zeros(2, 5, 6), history_valid=torch.ones(2, 5, dtype=torch.uint8))
    assert b.future_valid.dtype == torch.bool and bool(b.future_valid.all())
    assert b.history_valid.dtype == torch.bool


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"history": torch.zeros(3, 5)}, r"Batch.history must be a tensor \[3, \*, \*\]"),
        ({"history_valid": torch.ones(3, 4, dtype=torch.bool)}, r"Batch.history_valid must be a tensor \[3, 5\]"),
        ({"future": torch.zeros(3, 8, 3)}, r"Batch.future must be a tensor \[3, \*, 2\]"),
        ({"future_valid": torch.ones(3, 7, dtype=torch.bool)}, r"Batch.future_valid must be a tensor \[3, 8\]"),
        ({"raster": torch.zeros(2, 3, 32, 32)}, r"Batch.raster must be a tensor \[3, \*, \*, \*\]"),
        ({"raster": torch.zeros(3, 3, 16, 32)}, r"Batch.raster is \(16, 32\) pixels but raster_geometry"),
        ({"neighbors": torch.zeros(3, 3, 4, 6)}, r"Batch.neighbors_valid must be a tensor \[3, 3, 4\]"),
        ({"neighbors_valid": None}, "neighbors and neighbors_valid come together"),
        ({"history_valid": None}, "history and history_valid come together"),
        ({"meta": [{}]}, r"Batch.meta has 1 entries for 3 samples"),
        ({"drivable": DrivableRegions([b""])}, r"Batch.drivable has 1 regions for 3 samples"),
        ({"oracle_futures": torch.zeros(3, 4, 8, 2)}, "oracle_futures and oracle_weights come together"),
        ({"oracle_futures": torch.zeros(3, 4, 7, 2), "oracle_weights": torch.ones(3, 4)},
         r"Batch.oracle_futures must be a tensor \[3, \*, 8, 2\]"),
        ({"oracle_futures": torch.zeros(2, 4, 8, 2), "oracle_weights": torch.ones(2, 4)},
         r"Batch.oracle_futures must be a tensor \[3, \*, 8, 2\]"),
        ({"oracle_futures": torch.zeros(3, 4, 8, 2), "oracle_weights": torch.ones(3, 5)},
         r"Batch.oracle_weights must be a tensor \[3, 4\]"),
        ({"oracle_futures": torch.zeros(3, 4, 8, 2), "oracle_weights": torch.ones(3, 4, dtype=torch.int64)},
         "Batch.oracle_weights must be floating point"),
        ({"oracle_futures": torch.full((3, 4, 8, 2), float("nan")), "oracle_weights": torch.ones(3, 4)},
         "Batch.oracle_futures contains NaN"),
        ({"oracle_futures": torch.zeros(3, 4, 8, 2), "oracle_weights": -torch.ones(3, 4)},
         r"Batch.oracle_weights must be finite and >= 0"),
        ({"oracle_futures": torch.zeros(3, 4, 8, 2), "oracle_weights": torch.full((3, 4), float("inf"))},
         r"Batch.oracle_weights must be finite and >= 0"),
    ],
)
def test_bad_fields_are_named(change: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(random_batch(3), **change)


def test_neighbors_must_share_the_history_layout() -> None:
    batch = random_batch(2)
    with pytest.raises(ValueError, match="history's S, D"):
        dataclasses.replace(batch, neighbors=batch.neighbors[..., :3])


def test_drivable_regions_checks() -> None:
    dist = torch.zeros(2, TINY_FIELD.height, TINY_FIELD.width)
    with pytest.raises(ValueError, match="Batch.drivable.dist must be a tensor"):
        DrivableRegions([b""] * 3, dist)
    with pytest.raises(ValueError, match="cells but its geometry"):
        DrivableRegions([b""] * 2, dist[:, :-1], TINY_FIELD)
    r = random_batch(2).drivable.refinement
    with pytest.raises(ValueError, match="come together, with dist"):
        DrivableRegions([b""] * 2, None, TINY_FIELD, refinement=r)
    with pytest.raises(ValueError, match=r"Batch.drivable.kink_index must be a tensor \[2, 30, 20\]"):
        DrivableRegions([b""] * 2, dist, TINY_FIELD, dataclasses.replace(r, kink_index=r.kink_index[:, :-1]))
    with pytest.raises(ValueError, match=r"Batch.drivable.segments must be a tensor \[2, \*, 9\]"):
        dataclasses.replace(r, segments=r.segments[..., :8])
    with pytest.raises(ValueError, match=r"Batch.drivable.kink_segments must be a tensor \[2, \*, \*\]"):
        BoundaryRefinement(r.kink_index, r.kink_segments[:1], r.segments)
    with pytest.raises(ValueError, match=r"kink_segments needs >= 2 rows"):
        BoundaryRefinement(r.kink_index, r.kink_segments[:, :1], r.segments)
    flat = random_batch_dict(2)
    del flat["drivable_segments"]
    with pytest.raises(ValueError, match="kink_index, kink_segments and segments come together"):
        Batch.from_dict(flat)


def test_geometries_in_meta_must_agree() -> None:
    metas = [{"g": TINY_FIELD.to_dict()}, {"g": TINY_FIELD.scaled(0.5).to_dict()}]
    with pytest.raises(ValueError, match="share one"):
        shared_meta_value(metas, "g")
    with pytest.raises(ValueError, match=r'Batch.meta\[1\]\["g"\]'):
        shared_meta_value([{"g": TINY_FIELD.to_dict()}, {"g": {}}], "g")
    with pytest.raises(ValueError, match='"g" is missing for some samples'):
        shared_meta_value([{"g": TINY_FIELD.to_dict()}, {}], "g")
    assert shared_meta_value([{}, {}], "g") is None


def test_require_names_the_reader_and_the_missing_fields() -> None:
    batch = Batch(future=torch.zeros(2, 8, 2))
    assert batch.require("future", by="x") is batch.future
    with pytest.raises(ValueError, match=r"MyModel reads Batch.history, Batch.raster"):
        batch.require("history", "raster", "future", by="MyModel")


def test_frozen_and_dict_style_access_is_refused_with_a_hint() -> None:
    batch = random_batch(2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        batch.future = None
    with pytest.raises(TypeError, match=r"batch.future, not batch\['future'\]"):
        batch["future"]
    with pytest.raises(TypeError, match="slice"):
        batch[0]


def test_slicing_selects_samples_everywhere() -> None:
    batch = random_batch(4)
    for index, rows in ((slice(1, 3), [1, 2]), ([3, 0], [3, 0]), (torch.tensor([2]), [2])):
        sub = batch[index]
        assert len(sub) == len(rows)
        assert torch.equal(sub.history, batch.history[rows]) and torch.equal(sub.raster, batch.raster[rows])
        assert torch.equal(sub.drivable.dist, batch.drivable.dist[rows])
        assert [m["actor_id"] for m in sub.meta] == [batch.meta[i]["actor_id"] for i in rows]
        assert sub.drivable.wkb == [batch.drivable.wkb[i] for i in rows]
        assert sub.raster_geometry == batch.raster_geometry and sub.drivable.geometry == batch.drivable.geometry


def test_the_oracle_travels_with_the_batch() -> None:
    flat = random_batch_dict(4)
    flat["oracle_futures"] = torch.randn(4, 6, 8, 2)
    flat["oracle_weights"] = torch.rand(4, 6)
    batch = Batch.from_dict(flat)
    back = batch.to_dict()
    assert torch.equal(back["oracle_futures"], flat["oracle_futures"])
    assert torch.equal(back["oracle_weights"], flat["oracle_weights"])
    sub = batch[[3, 1]]
    assert torch.equal(sub.oracle_futures, flat["oracle_futures"][[3, 1]])
    assert torch.equal(sub.oracle_weights, flat["oracle_weights"][[3, 1]])
    moved = batch.to(torch.device("meta"))
    assert moved.oracle_futures.device.type == "meta" and moved.oracle_weights.device.type == "meta"
    assert random_batch(2).oracle_futures is None and "oracle_futures" not in random_batch(2).to_dict()
    # without a future, the time layout gives T
    from scgan_zoo.schema import PAPER_LAYOUT

    with pytest.raises(ValueError, match=r"Batch.oracle_futures must be a tensor \[1, \*, 8, 2\]"):
        Batch(oracle_futures=torch.zeros(1, 2, 12, 2), oracle_weights=torch.ones(1, 2), time_layout=PAPER_LAYOUT)


def test_to_float_converts_the_loader_dtypes_once() -> None:
    flat = random_batch_dict(2)
    flat["raster"] = (flat["raster"] * 255).to(torch.uint8)
    flat["drivable_dist"] = flat["drivable_dist"].half()
    batch = Batch.from_dict(flat)
    f = batch.to_float()
    assert f.raster.dtype == torch.float32 and torch.equal(f.raster * 255, batch.raster.float())
    assert f.drivable.dist.dtype == torch.float32 and f.drivable.refinement.kink_index.dtype == torch.int16
    assert f.to_float() is f


def test_lightning_moves_it_and_it_pickles() -> None:
    # Lightning moves a batch with its .to(); dataloader workers send it pickled.
    batch = random_batch(2)
    moved = move_data_to_device(batch, torch.device("cpu"))
    assert isinstance(moved, Batch) and torch.equal(moved.future, batch.future)
    again = pickle.loads(pickle.dumps(batch))
    assert torch.equal(again.drivable.refinement.segments, batch.drivable.refinement.segments) and again.meta == batch.meta
    assert moved.device == torch.device("cpu")


def test_unknown_keys_are_refused() -> None:
    with pytest.raises(KeyError, match="unknown keys"):
        Batch.from_dict({"future": torch.zeros(1, 8, 2), "futures": torch.zeros(1, 8, 2)})
    with pytest.raises(KeyError, match="without the drivable polygons"):
        Batch.from_dict({"future": torch.zeros(1, 8, 2), "drivable_dist": torch.zeros(1, 3, 3)})


def test_the_time_layout_comes_from_meta_and_must_fit_the_arrays() -> None:
    from scgan_zoo.schema import PAPER_LAYOUT, TimeLayout

    flat = random_batch_dict(2)
    for m in flat["meta"]:
        m["time_layout"] = PAPER_LAYOUT.to_dict()
    batch = Batch.from_dict(flat)
    assert batch.time_layout == PAPER_LAYOUT and batch[0:1].time_layout == PAPER_LAYOUT
    with pytest.raises(ValueError, match="Batch.future has 8 points but time_layout is 5 past states"):
        dataclasses.replace(batch, time_layout=TimeLayout(5, 0.1, 12, 0.4))
    with pytest.raises(ValueError, match="Batch.history has 5 rows"):
        dataclasses.replace(batch, time_layout=TimeLayout(8, 0.4, 8, 0.5))


def test_made_once_checked_once_moving_and_slicing_check_nothing_again(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    for cls in (Batch, DrivableRegions, BoundaryRefinement):
        check = cls.__post_init__
        monkeypatch.setattr(cls, "__post_init__", lambda self, check=check, name=cls.__name__: calls.append(name) or check(self))
    flat = random_batch_dict(4)
    flat["drivable_dist"] = flat["drivable_dist"].half()
    batch = Batch.from_dict(flat)
    assert sorted(calls) == ["Batch", "BoundaryRefinement", "DrivableRegions"]  # where the data enters
    calls.clear()
    moved = batch.to("cpu").to_float()[1:3][[1, 0]].apply(torch.clone)
    assert calls == []
    assert torch.equal(moved.history, batch.history[[2, 1]]) and moved.drivable.dist.dtype == torch.float32
    r, r0 = moved.drivable.refinement, batch.drivable.refinement
    assert torch.equal(r.segments, r0.segments[[2, 1]]) and torch.equal(r.kink_index, r0.kink_index[[2, 1]])
    assert moved.drivable.wkb == [batch.drivable.wkb[2], batch.drivable.wkb[1]] and len(moved.meta) == 2
    dataclasses.replace(moved, raster=moved.raster.clone())  # a changed batch is checked again
    assert calls == ["Batch"]


def test_window_index_numbers_windows_and_splits_a_window_that_occurs_twice() -> None:
    """A window's samples share an index; a window whose samples occur twice (a training stream ending one pass
    and starting the next in one batch) is two windows; without actor ids a window stays one."""
    d = random_batch_dict(7)
    ids = [("a", "1"), ("a", "2"), ("b", "7"), ("a", "1"), ("a", "2"), ("c", "1"), ("b", "7")]
    for m, (w, actor) in zip(d["meta"], ids, strict=True):
        m.update(window=w, actor_id=actor)
    assert Batch.from_dict(d).window_index(by="test").tolist() == [0, 0, 1, 2, 2, 3, 4]
    for m in d["meta"]:
        del m["actor_id"]
    assert Batch.from_dict(d).window_index(by="test").tolist() == [0, 0, 1, 0, 0, 2, 1]
    d["meta"][3].pop("window")
    with pytest.raises(ValueError, match=r'test: needs Batch.meta\["window"\].*\[3\]'):
        Batch.from_dict(d).window_index(by="test")
