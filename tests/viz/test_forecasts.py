"""``python -m scgan_zoo.viz``: a PNG per scenario from a submission file over the Argoverse 2 sample."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scgan_zoo.sources.argoverse2 import find_scenarios, load_tracks
from scgan_zoo.tasks import write_submission
from scgan_zoo.viz.forecasts import main


def test_one_png_per_scenario(av2_sample: Path, tmp_path: Path) -> None:
    scenario = find_scenarios(av2_sample)[0]
    data = load_tracks(scenario)
    i = data.tracks.ids.index(data.focal_track_id)
    now = data.tracks.states[i, 49, :2]
    straight = now + np.linspace(1, 30, 60)[:, None] * np.array([1.0, 0.0])
    far = straight + 500.0  # off every drivable area
    sub = {data.scenario_id: (np.array([0.7, 0.3]), {data.focal_track_id: np.stack((straight, far))})}
    path = write_submission(sub, tmp_path / "sub.parquet")
    (png,) = main(["--predictions", str(path), "--root", str(av2_sample), "--out", str(tmp_path / "fig")])
    assert png == tmp_path / "fig" / f"{data.scenario_id}.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    with pytest.raises(SystemExit, match="not-there"):
        main(["--predictions", str(path), "--root", str(av2_sample), "--out", str(tmp_path / "fig"),
              "--scenarios", "not-there"])
