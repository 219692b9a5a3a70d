"""A paper-tables run record as `benchmarks.paper_tables.run_one` writes it (the fields the report reads)."""

from __future__ import annotations

from benchmarks.paper_report import COLUMNS


def record(model: str, seed: int, l2: float, lrs=(2e-4, 5e-4)) -> dict:
    metrics = {k: l2 for k, _ in COLUMNS}
    return {"model": model, "seed": seed, "metrics": metrics, "task": "TrajectoryGAN", "config": f"configs/models/{model}.yaml",
            "learning_rates": {"generator": lrs[0], "critic": lrs[1]}, "generator_steps": 10, "training_batches": 30,
            "batch_size": 4, "data_root": "d", "cli_args": ["--model.init_args.x", "1"],
            "data_counts": {"train": {"scenes": 1, "samples": 5}, "test": {"scenes": 1, "samples": 3}}}


def scene_record(values: dict[str, dict[str, float]], counts: dict[str, int] | None = None) -> dict:
    """A ``test_per_scene`` record (`benchmarks.common.evaluate(per_scene=True)`): per scene the value of each
    column times its scene's count (default 10) as the sum, and the count."""
    counts = counts or {}
    return {scene: {"actors": counts.get(scene, 10), "sums": {k: v * counts.get(scene, 10) for k, v in cols.items()},
                    "counts": {k: counts.get(scene, 10) for k in cols}} for scene, cols in values.items()}
