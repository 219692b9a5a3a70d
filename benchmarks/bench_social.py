"""Social models' training-step time: the zoo's pooling against the dense reference on the same batches in
the same run.

    python benchmarks/bench_social.py --data /tmp/eth_ucy/eth --batches 3 --threads 1
    python benchmarks/bench_social.py --data /tmp/eth_ucy/eth --model social_gan_20vp20

``social_lstm``: padding rows dropped and the social tensor embedded from its occupied cells, against every
neighbour row and the full ``[B, A, grid^2, H]`` tensor through the embedding; one step is ``nll`` forward +
backward. ``social_gan_20vp20`` (pool-once decoder): the pooling module run for the target alone, against
it run for every agent of the sample (``B A^2`` pairs) and the target's row kept; one step is the
generator's 20 samples forward + backward.

Prints JSON: seconds per step for each path, their ratio, and the largest difference of the two losses
(the paths compute the same function).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from unittest import mock

import torch
import torch.nn.functional as F

from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.models import social
from scgan_zoo.models.social import PoolHiddenNet, SocialLSTM, social_gan_20vp20


def dense_agent_tracks(batch):
    """`social.agent_tracks` without dropping the padding rows."""
    hist, hist_valid, nbrs, nbrs_valid = batch.history, batch.history_valid, batch.neighbors, batch.neighbors_valid
    pos = torch.cat((hist[:, None, :, :2], nbrs[..., :2]), dim=1)
    valid = torch.cat((hist_valid[:, None], nbrs_valid), dim=1)
    return torch.where(valid[..., None], pos, torch.zeros_like(pos)), valid


def dense_step(self, vel, pos, present, update, h, c):
    """`SocialLSTM._step` with the dense social tensor."""
    pooled = social.social_tensor(pos, h, present, self.neighborhood_size, self.grid_size)
    x = torch.cat((F.relu(self.input_embedding(vel)), F.relu(self.tensor_embedding(pooled.flatten(2)))), dim=-1)
    return social._lstm_step(self.cell, x, h, c, update)


_pool_forward = PoolHiddenNet.forward


def dense_pool(self, hidden, pos, present, queries=None):
    """`PoolHiddenNet.forward` for every agent, then the asked rows kept."""
    return _pool_forward(self, hidden, pos, present)[:, : queries or hidden.shape[1]]


def time_steps(loss_fn, model: torch.nn.Module, batches: list, repeats: int) -> tuple[float, list[float]]:
    losses, t0 = [], time.perf_counter()
    for _ in range(repeats):
        for i, b in enumerate(batches):
            model.zero_grad()
            torch.manual_seed(i)  # the same noise for both paths
            loss = loss_fn(model, b)
            loss.backward()
            losses.append(float(loss.detach()))
    return (time.perf_counter() - t0) / (repeats * len(batches)), losses


def lstm_loss(model, batch):
    return model.nll(batch)


def gan_loss(model, batch):
    samples = model.generator(batch, num_samples=20)
    valid = batch.future_valid[:, None, :, None].to(samples.dtype)
    return (((samples - batch.future[:, None]) ** 2) * valid).mean()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="a dataset root (e.g. one converted ETH/UCY scene)")
    p.add_argument("--split", default="train")
    p.add_argument("--batches", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--neighborhood-size", type=float, default=2.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--model", choices=("social_lstm", "social_gan_20vp20"), default="social_lstm")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    dm = TrajectoryDataModule(root=a.data, batch_size=a.batch_size, num_workers=0, shuffle_buffer=2000, seed=0)
    loader = dm.train_dataloader() if a.split == "train" else dm.val_dataloader()
    batches = [b for _, b in zip(range(a.batches), loader, strict=False)]  # the loader is longer
    torch.manual_seed(0)
    layout = batches[0].time_layout
    if a.model == "social_lstm":
        model, loss_fn = SocialLSTM(neighborhood_size=a.neighborhood_size, time_layout=layout), lstm_loss
        dense = (mock.patch.object(social, "agent_tracks", dense_agent_tracks), mock.patch.object(SocialLSTM, "_step", dense_step))
    else:
        model, loss_fn = social_gan_20vp20(time_layout=layout), gan_loss
        dense = (mock.patch.object(PoolHiddenNet, "forward", dense_pool),)
    zoo_s, zoo_losses = time_steps(loss_fn, model, batches, a.repeats)
    with contextlib.ExitStack() as stack:
        for patch in dense:
            stack.enter_context(patch)
        dense_s, dense_losses = time_steps(loss_fn, model, batches, a.repeats)
    print(json.dumps({
        "model": a.model, "data": a.data, "batches": len(batches), "batch_size": a.batch_size, "threads": a.threads,
        "neighbor_rows": int(batches[0].neighbors.shape[1]),
        "observed_rows_per_batch": [int(b.neighbors_valid.any(2).any(0).sum()) for b in batches],
        "dense_reference_s_per_step": round(dense_s, 3), "zoo_s_per_step": round(zoo_s, 3),
        "speedup": round(dense_s / zoo_s, 1),
        "max_loss_difference": max(abs(x - y) for x, y in zip(zoo_losses, dense_losses, strict=True)),
    }, indent=2))


if __name__ == "__main__":
    main()
