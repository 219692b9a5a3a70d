"""Pretrained zoo checkpoints (timm-style ``<model>.<tag>`` names), verified by SHA-256.

    from scgan_zoo.zoo import list_pretrained, load_pretrained
    task = load_pretrained("scgan.quickstart_l2_synth")      # a TrajectoryGAN in eval mode
    samples = task(batch, num_samples=20)                      # [B, 20, 8, 2]

A checkpoint file holds the model weights and the full training config (as ``python -m scgan_zoo fit``
saved it) without optimizer states; ``export`` makes one from a training checkpoint:

    python -m scgan_zoo.zoo export --ckpt runs/.../last.ckpt --out scgan_zoo/weights/NAME.ckpt

The entries are declared next to their models (`scgan_zoo.models.registry.register_pretrained`); each
records what it was trained on, for how long, and the test metrics measured with it, so a user knows
exactly what the weights are (and are not) good for. Files ship inside the package
(``scgan_zoo/weights``) or are looked up under ``$SCGAN_ZOO_WEIGHTS`` (for larger, downloaded ones).
``scgan_zoo.models.create_model("scgan", pretrained=<tag>)`` gives the network alone.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import torch

from scgan_zoo.io import atomic_path
from scgan_zoo.models.registry import (
    PRETRAINED,
    WEIGHTS_DIR,
    PretrainedCfg,
    list_pretrained,
    pretrained_cfg,
    register_pretrained,
    sha256_of,
    weights_path,
)

__all__ = [
    "PRETRAINED", "WEIGHTS_DIR", "PretrainedCfg", "export_checkpoint", "list_pretrained", "load_pretrained",
    "register_pretrained", "sha256_of", "weights_path",
]

def load_pretrained(name: str, map_location: str | torch.device = "cpu") -> Any:
    """The task (e.g. `TrajectoryGAN`) of a pretrained checkpoint, weights verified, in eval mode."""
    cfg = pretrained_cfg(name)
    path = weights_path(cfg)
    module, cls = cfg.task.rsplit(".", 1)
    task_cls = getattr(__import__(module, fromlist=[cls]), cls)
    task = task_cls.load_from_checkpoint(path, map_location=map_location)
    return task.eval()


def export_checkpoint(ckpt: Path, out: Path) -> str:
    """Strip a training checkpoint to weights + config (atomically written); returns its SHA-256."""
    data = torch.load(ckpt, map_location="cpu", weights_only=False)
    keep = {k: data[k] for k in ("state_dict", "hyper_parameters", "pytorch-lightning_version",
                                 "hparams_name", "epoch", "global_step") if k in data}
    if "state_dict" not in keep or "hyper_parameters" not in keep:
        raise ValueError(f"{ckpt}: not a Lightning checkpoint with state_dict and hyper_parameters")
    out = Path(out)
    with atomic_path(out) as tmp:
        torch.save(keep, tmp)
    return sha256_of(out)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m scgan_zoo.zoo", description="Pretrained zoo checkpoints.")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="list the pretrained checkpoints")
    e = sub.add_parser("export", help="strip a training checkpoint to weights + config for the zoo")
    e.add_argument("--ckpt", type=Path, required=True)
    e.add_argument("--out", type=Path, required=True)
    a = p.parse_args(argv)
    if a.cmd == "list":
        for n in list_pretrained():
            c = PRETRAINED[n]
            print(f"{n}: {c.trained_on}, {c.generator_steps} generator steps ({c.config})")
    else:
        print(export_checkpoint(a.ckpt, a.out))


if __name__ == "__main__":
    main()
