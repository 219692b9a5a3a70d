"""SHA-256 of the task's state dict after a few seeded training steps of the Quickstart config. Prints JSON.

    PYTHONPATH=$PWD python benchmarks/train_hash.py                 # 4 generator steps, configs/quickstart.yaml
    PYTHONPATH=$PWD python benchmarks/train_hash.py -- --model.init_args.variety_loss_weight 0   # GAN-only SC-GAN
    PYTHONPATH=/path/to/other/checkout python benchmarks/train_hash.py --data /tmp/hash_data \
        --config /path/to/other/checkout/configs/quickstart.yaml      # the same run on another commit

The run is ``python -m scgan_zoo fit --config configs/quickstart.yaml --trainer.max_steps 4
--trainer.limit_val_batches 0 --data.num_workers 0`` (in this process, through `scgan_zoo.cli.cli_main`) on the
CPU with one thread, no logger, checkpoint or progress bar, and the Quickstart's synthetic world shrunk to
``--scenes`` scenes (written to ``--data`` once; reuse the folder to compare commits on the same bytes). The
arguments after ``--`` are appended to the command line (e.g. an option under test).

Run it as a file, not with ``-m``: ``python -m`` puts the working directory ahead of ``PYTHONPATH`` and would
import the package of the checkout you stand in; the ``package`` field of the output says which one ran.

What it is for: an option added to the training step must leave the default path bit-identical. Run this with
the option off on the commit before the change and on the change (``PYTHONPATH`` picks the package that is
imported; the model, the random stream and the order of the operations all feed the hash) and compare.
The hash covers every tensor of ``TrajectoryGAN.state_dict()`` (names, dtypes, shapes and bytes, in name order).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]  # not `benchmarks.common`: this file must run against any checkout


def state_dict_sha256(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 over ``state``'s tensors in name order: each name, dtype, shape and the raw bytes (CPU, contiguous)."""
    digest = hashlib.sha256()
    for name in sorted(state):
        tensor = state[name].detach().cpu().contiguous()
        digest.update(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes() if tensor.numel() else b"")
    return digest.hexdigest()


def fit_args(config: Path, data: Path, out: Path, steps: int, scenes: int, extra: list[str]) -> list[str]:
    """The ``fit`` command line: ``config`` (the Quickstart's), ``steps`` generator steps, tiny and quiet."""
    return [
        "fit", "--config", str(config),
        "--trainer.max_steps", str(steps), "--trainer.limit_val_batches", "0", "--data.num_workers", "0",
        "--trainer.accelerator", "cpu", "--trainer.logger", "false", "--trainer.enable_checkpointing", "false",
        "--trainer.callbacks", "[]", "--trainer.enable_progress_bar", "false",
        "--trainer.enable_model_summary", "false", "--trainer.default_root_dir", str(out),
        "--data.root", str(data), "--data.synthetic.scenes", str(scenes), "--data.synthetic.workers", "1",
        *extra,
    ]


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        cut = argv.index("--")
        argv, extra = argv[:cut], argv[cut + 1:]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=None, help="dataset folder (written if empty; default: a temporary one)")
    parser.add_argument("--config", type=Path, default=REPO / "configs" / "quickstart.yaml",
                        help="the config (default: this checkout's configs/quickstart.yaml)")
    parser.add_argument("--steps", type=int, default=4, help="generator steps (default 4)")
    parser.add_argument("--scenes", type=int, default=6, help="synthetic scenes when the data is written (default 6)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    from scgan_zoo.cli import cli_main, quiet_lightning

    quiet_lightning()
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data if args.data is not None else Path(tmp) / "data"
        sys.argv = sys.argv[:1]  # LightningCLI reads the command line given to it, not this script's
        cli = cli_main(fit_args(args.config, data, Path(tmp) / "run", args.steps, args.scenes, extra))
        task = cli.model
        import scgan_zoo

        print(json.dumps({
            "sha256": state_dict_sha256(task.state_dict()),
            "package": str(Path(scgan_zoo.__file__).resolve().parent),
            "generator_steps": int(getattr(task, "generator_steps", -1)),
            "critic_steps": int(getattr(task, "critic_steps", -1)),
            "tensors": len(task.state_dict()),
            "extra_args": extra,
        }, indent=1))


if __name__ == "__main__":
    main()
