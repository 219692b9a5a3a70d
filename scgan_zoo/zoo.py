"""Pretrained zoo checkpoints (timm-style ``<model>.<tag>`` names), verified by SHA-256.

    from scgan_zoo.zoo import list_pretrained, load_pretrained
    task = load_pretrained("scgan.quickstart_l2_synth")      # a TrajectoryGAN in eval mode
    samples = task(batch, num_samples=20)                      # [B, 20, 8, 2]

A checkpoint file holds the model weights and the full training config (as ``python -m scgan_zoo fit``
saved it) without optimizer states; ``export`` makes one from a training checkpoint:

    python -m scgan_zoo.zoo export --ckpt runs/.../last.ckpt --out scgan_zoo/weights/NAME.ckpt

Each entry records what it was trained on, for how long, and the test metrics measured with it, so
a user knows exactly what the weights are (and are not) good for. Files ship inside the package
(``scgan_zoo/weights``) or are looked up under ``$SCGAN_ZOO_WEIGHTS`` (for larger, downloaded ones).
"""

from __future__ import annotations

import argparse
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from scgan_zoo.io import atomic_path

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"


@dataclass(frozen=True)
class PretrainedCfg:
    """One pretrained checkpoint of a registered model (see the module docstring)."""

    name: str  # "<registered model>.<tag>"
    file: str  # file name under the weights folder
    sha256: str
    task: str  # LightningModule class that loads it
    trained_on: str
    config: str
    generator_steps: int
    metrics: dict[str, float] = field(default_factory=dict)  # test split, measured with this file
    notes: str = ""


PRETRAINED: dict[str, PretrainedCfg] = {}


def register_pretrained(cfg: PretrainedCfg) -> PretrainedCfg:
    from scgan_zoo.models import is_model

    model = cfg.name.split(".", 1)[0]
    if not is_model(model):
        raise ValueError(f"pretrained {cfg.name!r}: {model!r} is not a registered model")
    PRETRAINED[cfg.name] = cfg
    return cfg


def list_pretrained(model: str | None = None) -> list[str]:
    """Names of the pretrained checkpoints, optionally of one registered model."""
    return sorted(n for n in PRETRAINED if model is None or n.split(".", 1)[0] == model)


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def weights_path(cfg: PretrainedCfg) -> Path:
    """Where the file of ``cfg`` is: ``$SCGAN_ZOO_WEIGHTS`` first, then the package's weights folder."""
    for folder in (os.environ.get("SCGAN_ZOO_WEIGHTS"), WEIGHTS_DIR):
        if folder and (Path(folder) / cfg.file).is_file():
            return Path(folder) / cfg.file
    raise FileNotFoundError(
        f"pretrained {cfg.name!r}: {cfg.file} not found in $SCGAN_ZOO_WEIGHTS or {WEIGHTS_DIR}"
    )


def load_pretrained(name: str, map_location: str | torch.device = "cpu") -> Any:
    """The task (e.g. `TrajectoryGAN`) of a pretrained checkpoint, weights verified, in eval mode."""
    try:
        cfg = PRETRAINED[name]
    except KeyError:
        raise ValueError(f"unknown pretrained checkpoint {name!r}; available: {', '.join(list_pretrained())}") from None
    path = weights_path(cfg)
    digest = sha256_of(path)
    if digest != cfg.sha256:
        raise ValueError(f"{path}: SHA-256 {digest} does not match the zoo entry {cfg.name!r} ({cfg.sha256}); "
                         "the file is corrupt or not the published one")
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


# ------------------------------------------------------------------------------ the zoo's entries
# Entries are added here with the measured metrics of their file (see the model card,
# scgan_zoo/models/README.md, for how each was trained).

register_pretrained(PretrainedCfg(
    name="scgan.quickstart_l2_synth",
    file="scgan.quickstart_l2_synth.ckpt",
    sha256="dfcf54ac8fd357c920350f57c7ee0f5af36a91dcbec22bbef7d470c2d76b07e3",
    task="scgan_zoo.tasks.TrajectoryGAN",
    trained_on="the built-in synthetic world as configs/quickstart.yaml writes it (36 scenes, seed 0; "
               "64 x 64 raster at 1 m/px), 2-core CPU, one thread",
    config="configs/quickstart.yaml with --trainer.max_steps 450 --data.num_workers 0",
    generator_steps=450,
    # test split (4 scenes, 435 samples), 20 samples per actor, measured with this file
    # (`python -m scgan_zoo test --config configs/quickstart.yaml --ckpt_path <file> --data.num_workers 0`)
    metrics={
        "l2_mean3_avg": 1.827, "l2_mean3_final": 4.510, "ord_mean3_avg": 0.077, "ord_mean3_final": 0.311,
        "orfp_mean3_avg": 5.90, "orfp_mean3_final": 18.70, "l2_min3_avg": 1.406, "l2_min3_final": 3.371,
        "l2_min20_avg": 1.071, "l2_min20_final": 2.419, "spread20_final": 1.583, "min20_over_mean3": 0.586,
    },
    notes="A small SC-GAN-l2 (variety loss 10, K 3) for trying the API on CPU, not a paper-size model: "
          "it expects the quickstart's 64 x 64 rasters at 1 m/px. Trained with the zoo's defaults that are not "
          "in the paper (input scales, full-map critic head, constant-velocity residual output, noise at every "
          "decoder layer; see the model card).",
))


if __name__ == "__main__":
    main()
