"""SHA-256 of the task's state dict after a few seeded training steps of the Quickstart config. Prints JSON.

    python -m benchmarks.train_hash                                     # 4 generator steps, configs/quickstart.yaml
    python -m benchmarks.train_hash --set model.init_args.variety_loss_weight=0   # GAN-only SC-GAN
    python -m benchmarks.train_hash --checkout /path/to/main --data /tmp/hash_data   # the same run on another checkout

The run is ``python -m scgan_zoo fit --config configs/quickstart.yaml --trainer.max_steps 4
--trainer.limit_val_batches 0 --data.num_workers 0`` (in this process, through `scgan_zoo.cli.cli_main`) on the
CPU with one thread, no logger, checkpoint or progress bar, and the Quickstart's synthetic world shrunk to
``--scenes`` scenes (written to ``--data`` once; reuse the folder to compare checkouts on the same bytes). Each
``--set KEY=VALUE`` appends ``--KEY VALUE`` to that command line (e.g. an option under test).

``--checkout`` imports ``scgan_zoo`` from another checkout (put first on ``sys.path``; its own
``configs/quickstart.yaml`` unless ``--config`` says otherwise); the ``package`` field of the output says which
one ran.

What it is for: an option added to the training step must leave the default path bit-identical. Run this with
the option off on the commit before the change and on the change and compare: the model, the random stream and
the order of the operations all feed the hash. It covers every tensor of ``TrajectoryGAN.state_dict()`` (names,
dtypes, shapes and bytes, in name order).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[1]  # not `benchmarks.common`, which imports scgan_zoo before --checkout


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
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkout", type=Path, default=None,
                        help="import scgan_zoo from this checkout (default: the one on the path)")
    parser.add_argument("--config", type=Path, default=None,
                        help="the config (default: the checkout's configs/quickstart.yaml)")
    parser.add_argument("--data", type=Path, default=None, help="dataset folder (written if empty; default: a temporary one)")
    parser.add_argument("--steps", type=int, default=4, help="generator steps (default 4)")
    parser.add_argument("--scenes", type=int, default=6, help="synthetic scenes when the data is written (default 6)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="append --KEY VALUE to the fit command line (repeatable)")
    args = parser.parse_args(argv)
    extra = []
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--set takes KEY=VALUE, got {item!r}")
        extra += [f"--{key.removeprefix('--')}", value]
    if args.checkout is not None:
        if not (args.checkout / "scgan_zoo" / "__init__.py").is_file():
            parser.error(f"--checkout {args.checkout}: no scgan_zoo package there")
        sys.path.insert(0, str(args.checkout.resolve()))
    config = args.config or (args.checkout or REPO) / "configs" / "quickstart.yaml"
    torch.set_num_threads(1)
    import scgan_zoo
    from scgan_zoo.cli import cli_main, quiet_lightning

    quiet_lightning()
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data if args.data is not None else Path(tmp) / "data"
        sys.argv = sys.argv[:1]  # LightningCLI reads the command line given to it, not this script's
        task = cli_main(fit_args(config, data, Path(tmp) / "run", args.steps, args.scenes, extra)).model
        state = task.state_dict()
        print(json.dumps({
            "sha256": state_dict_sha256(state),
            "package": str(Path(scgan_zoo.__file__).resolve().parent),
            "config": str(config),
            "generator_steps": int(getattr(task, "generator_steps", -1)),
            "critic_steps": int(getattr(task, "critic_steps", -1)),
            "tensors": len(state),
            "fit_args": extra,
        }, indent=1))


if __name__ == "__main__":
    main()
