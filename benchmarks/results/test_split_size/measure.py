"""Per-scene test metrics of the zoo's two 2000-step Table I checkpoints on a synthetic test split (issue 24).

    OMP_NUM_THREADS=1 python benchmarks/results/test_split_size/measure.py DATA_ROOT OUT.json

``benchmarks.common.evaluate(..., per_scene=True)``: the task's seeded test pass with `ByScene`; OUT.json holds,
per checkpoint, the test metrics and ``per_scene`` (the columns' sums and counts per test scene).
"""
import json
import sys
import time
from pathlib import Path

import torch

from benchmarks.common import evaluate, write_text
from scgan_zoo.data.datamodule import TrajectoryDataModule
from scgan_zoo.zoo import load_pretrained

torch.set_num_threads(1)
root, out = sys.argv[1], Path(sys.argv[2])
res = {}
for name in ("scgan.synthetic_2000steps", "gan_concat_scene.synthetic_2000steps"):
    t0 = time.perf_counter()
    r = evaluate(load_pretrained(name), TrajectoryDataModule(root=root, batch_size=64, num_workers=0), "test",
                 per_scene=True)
    res[name] = {**r, "seconds": round(time.perf_counter() - t0, 1)}
    write_text(out, json.dumps(res) + "\n")
