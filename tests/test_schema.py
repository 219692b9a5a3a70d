"""`TimeLayout`: validation, the instants it names, its offsets on a track grid."""

from __future__ import annotations

import pytest

from scgan_zoo.schema import AV2_BENCHMARK_LAYOUT, ETH_UCY_LAYOUT, PAPER_LAYOUT, TimeLayout


def test_the_layouts_of_the_benchmarks() -> None:
    assert PAPER_LAYOUT.history_times() == [-0.4, -0.3, -0.2, -0.1, 0.0]
    assert PAPER_LAYOUT.future_times() == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0]
    assert (ETH_UCY_LAYOUT.history_steps, ETH_UCY_LAYOUT.future_steps, ETH_UCY_LAYOUT.future_times()[-1]) == (8, 12, 4.8)
    assert AV2_BENCHMARK_LAYOUT.history_times()[0] == -4.9 and AV2_BENCHMARK_LAYOUT.future_times()[-1] == 6.0


def test_track_offsets_by_hand() -> None:
    h, f = PAPER_LAYOUT.track_offsets(0.1)
    assert h.tolist() == [-4, -3, -2, -1, 0] and f.tolist() == [5, 10, 15, 20, 25, 30, 35, 40]
    h, f = TimeLayout(3, 0.2, 2, 0.3).track_offsets(0.1)
    assert h.tolist() == [-4, -2, 0] and f.tolist() == [3, 6]
    h, f = ETH_UCY_LAYOUT.track_offsets(0.4)
    assert h.tolist() == list(range(-7, 1)) and f.tolist() == list(range(1, 13))
    with pytest.raises(ValueError, match="future_dt = 0.25 s is not a multiple of the tracks' 0.1 s"):
        TimeLayout(5, 0.1, 8, 0.25).track_offsets(0.1)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"history_steps": 0}, "history_steps must be an integer >= 1"),
    ({"future_steps": 2.0}, "future_steps must be an integer >= 1"),
    ({"future_dt": 0.0}, "future_dt must be > 0"),
])
def test_bad_layouts_are_named(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        TimeLayout(**kwargs)


def test_dict_round_trip_and_text() -> None:
    assert TimeLayout.from_dict(ETH_UCY_LAYOUT.to_dict()) == ETH_UCY_LAYOUT
    assert str(PAPER_LAYOUT) == "5 past states 0.1 s apart, 8 future points 0.5 s apart"
    with pytest.raises(ValueError, match="not a time layout"):
        TimeLayout.from_dict({"history_steps": 5})
