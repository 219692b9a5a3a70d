"""The 95% bootstrap intervals over test scenes of SC-GAN's ratios to GAN-concat-scene (and of its oracle coverage
and precision) from `measure.py`'s output, and the test scenes a +-0.05 interval needs (width ~ 1 / sqrt(scenes)).

    python benchmarks/results/test_split_size/bootstrap.py MEASURED.json
"""
import json
import math
import sys

import torch

from scgan_zoo.metrics.functional.bootstrap import bootstrap_ratio

r = json.load(open(sys.argv[1]))
a, b = r["scgan.synthetic_2000steps"]["per_scene"], r["gan_concat_scene.synthetic_2000steps"]["per_scene"]
scenes = sorted(a)
assert scenes == sorted(b)
n = len(scenes)


def arrays(per_scene, column):
    return (torch.tensor([[per_scene[s]["sums"][column] for s in scenes]], dtype=torch.float64),
            torch.tensor([[per_scene[s]["counts"][column] for s in scenes]], dtype=torch.float64))


out = {"scenes": n, "samples": sum(a[s]["actors"] for s in scenes), "resamples": 20000}
for column in ("ord_mean3_avg", "orfp_mean3_avg", "l2_min20_avg", "l2_mean3_avg"):
    value, low, high = bootstrap_ratio(*arrays(a, column), *arrays(b, column), resamples=20000)
    half = (high - low) / 2
    out[f"ratio {column}"] = {"ratio": round(value, 4), "interval": [round(low, 4), round(high, 4)],
                              "half_width": round(half, 4), "scenes_for_0.05": math.ceil(n * (half / 0.05) ** 2)}
for column in ("oracle_coverage20", "oracle_precision20"):
    value, low, high = bootstrap_ratio(*arrays(a, column), resamples=20000)
    out[f"scgan {column}"] = {"value": round(value, 4), "interval": [round(low, 4), round(high, 4)],
                              "half_width": round((high - low) / 2, 4)}
print(json.dumps(out, indent=1))
