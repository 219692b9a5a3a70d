"""ETH/UCY pedestrian files -> `Scene` (the only module that knows their format).

A file holds one observation per line, ``frame_id  pedestrian_id  x  y`` separated by tabs or spaces (x, y
in metres, the scene's world frame); frames are 10 apart (0.4 s, 2.5 Hz). The leave-one-out benchmark
folders are ``<scene>/{train,val,test}/*.txt`` (see ``../shared/data/eth_ucy/README.md``).

`read_eth_ucy` puts a file on the grid of its frames (``T = (last - first) / 10 + 1`` rows, 0.4 s apart;
rows where nobody is observed stay invalid) with an empty map. Bad input is an `EthUcyError` naming the
file and line: a line without four numeric fields, a frame before the previous line's (unsorted), a frame
off the 10-frame grid, a second row for the same (frame, pedestrian), and a pedestrian who disappears and
comes back (a gap). With ``skip_bad`` such lines are dropped and counted instead (a gap then splits the
pedestrian into two tracks, ``<id>`` and ``<id>#1``). The states' velocity, heading and the rest are
derived from each whole track (`scgan_zoo.scene.states_from_positions`); samples recompute them from
the observed part only (`scgan_zoo.data.windows`).
"""

from __future__ import annotations

import logging
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scgan_zoo.scene import Map, Scene, Tracks, states_from_positions

log = logging.getLogger(__name__)

FRAME_STEP = 10  # frame ids between consecutive observations
DT = 0.4  # seconds between them
PEDESTRIAN_SIZE = (0.5, 0.5)  # footprint (length, width), metres


class EthUcyError(ValueError):
    """Bad ETH/UCY input; the message names the file and line."""

    def __init__(self, path: Path, line: int | None, message: str) -> None:
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")
        self.path, self.line = path, line


@dataclass
class EthUcyReport:
    """What `read_eth_ucy` dropped (with ``skip_bad``) and found."""

    rows: int = 0
    pedestrians: int = 0
    dropped: Counter[str] = field(default_factory=Counter)  # reason -> lines


def _parse(path: Path, skip_bad: bool, report: EthUcyReport) -> np.ndarray:
    """``[n, 4]`` rows (frame, pedestrian, x, y) with their line numbers ``[n]`` checked line by line."""
    rows: list[tuple[float, float, float, float, int]] = []
    last_frame = -np.inf
    for number, text in enumerate(path.read_text().splitlines(), start=1):
        if not text.strip():
            continue
        parts = text.split()
        bad: tuple[str, str] | None = None  # (kind, message)
        try:
            values = [float(x) for x in parts]
        except ValueError:
            values, bad = [], ("non-numeric field", f"non-numeric field in {text.strip()!r}")
        if bad is None and len(values) != 4:
            bad = ("wrong field count", f"expected 4 fields (frame, pedestrian, x, y), got {len(values)}")
        if bad is None and not all(np.isfinite(values)):
            bad = ("non-finite value", f"non-finite value in {text.strip()!r}")
        if bad is None and values[0] < last_frame:
            bad = ("unsorted frame", f"frame {values[0]:g} comes after frame {last_frame:g}: the file must be "
                   "sorted by frame")
        if bad is not None:
            if not skip_bad:
                raise EthUcyError(path, number, bad[1])
            report.dropped[bad[0]] += 1
            continue
        last_frame = values[0]
        rows.append((*values, number))
    if not rows:
        raise EthUcyError(path, None, "no observations")
    return np.asarray(rows, dtype=np.float64)


def read_eth_ucy(path: str | Path, skip_bad: bool = False) -> tuple[Scene, EthUcyReport]:
    """One ETH/UCY file as a `Scene` of pedestrians on its frame grid (see the module docstring)."""
    path = Path(path)
    report = EthUcyReport()
    data = _parse(path, skip_bad, report)
    frame, ped, lines = data[:, 0], data[:, 1], data[:, 4].astype(int)
    first = frame.min()
    offset = (frame - first) / FRAME_STEP
    off_grid = np.abs(offset - np.round(offset)) > 1e-6
    if off_grid.any():
        i = int(np.argmax(off_grid))
        if not skip_bad:
            raise EthUcyError(path, int(lines[i]), f"frame {frame[i]:g} is not on the {FRAME_STEP}-frame grid "
                              f"starting at {first:g}")
        report.dropped["off-grid frame"] += int(off_grid.sum())
        data, offset, lines = data[~off_grid], offset[~off_grid], lines[~off_grid]
        frame, ped = data[:, 0], data[:, 1]
    step = np.round(offset).astype(np.int64)
    T = int(step.max()) + 1

    ids: list[str] = []
    columns: dict[str, int] = {}
    xy = []
    valid = []
    last_step: dict[str, int] = {}
    current: dict[str, str] = {}  # pedestrian id -> its track's key (a new one after a gap, with skip_bad)
    for i in np.argsort(ped, kind="stable"):  # each pedestrian's rows, in file (= frame) order
        pid = f"{ped[i]:g}"
        if pid in last_step and step[i] == last_step[pid]:
            if not skip_bad:
                raise EthUcyError(path, int(lines[i]), f"a second row for pedestrian {pid} at frame {frame[i]:g}")
            report.dropped["duplicate row"] += 1
            continue
        if pid in last_step and step[i] != last_step[pid] + 1:  # back after missing frames
            if not skip_bad:
                raise EthUcyError(path, int(lines[i]), f"pedestrian {pid} reappears at frame {frame[i]:g} after a "
                                  f"gap (last seen at frame {first + last_step[pid] * FRAME_STEP:g})")
            report.dropped["gap"] += 1
            current[pid] = f"{pid}#{sum(1 for k in columns if k.split('#')[0] == pid)}"
        current.setdefault(pid, pid)
        key = current[pid]
        if key not in columns:
            columns[key] = len(ids)
            ids.append(key)
            xy.append(np.zeros((T, 2)))
            valid.append(np.zeros(T, dtype=bool))
        c = columns[key]
        xy[c][step[i]] = data[i, 2:4]
        valid[c][step[i]] = True
        last_step[pid] = int(step[i])
    xy_arr, valid_arr = np.stack(xy), np.stack(valid)
    states = np.stack([states_from_positions(xy_arr[n], valid_arr[n], dt=DT) for n in range(len(ids))])
    report.rows, report.pedestrians = int(valid_arr.sum()), len(ids)
    tracks = Tracks(ids=ids, object_types=["pedestrian"] * len(ids),
                    sizes=np.tile(np.array(PEDESTRIAN_SIZE), (len(ids), 1)), states=states, valid=valid_arr)
    scene = Scene(scene_id=path.stem, map=Map(), tracks=tracks, timestamps=(first + np.arange(T) * FRAME_STEP) / 25.0,
                  source="eth_ucy")
    if sum(report.dropped.values()):
        log.warning("%s: dropped %s", path, dict(report.dropped))
    return scene, report


def find_split_files(root: str | Path) -> dict[str, list[Path]]:
    """The ``*.txt`` files of each split folder (``train``, ``val``, ``test``) of one leave-one-out scene."""
    root = Path(root)
    out = {split: sorted((root / split).glob("*.txt")) for split in ("train", "val", "test") if (root / split).is_dir()}
    if not any(out.values()):
        raise FileNotFoundError(f"{root}: no train/val/test folders with *.txt files (ETH/UCY leave-one-out layout)")
    return out
