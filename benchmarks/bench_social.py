"""Social models' step time: the zoo's paths against the references they replace, on the same batches in the
same run.

    python -m benchmarks.bench_social --data /tmp/eth_ucy/eth --batches 3 --threads 1
    python -m benchmarks.bench_social --data /tmp/eth_ucy/univ --split test --mode sample --references previous
    python -m benchmarks.bench_social --data /tmp/eth_ucy/eth --model social_gan_20vp20

``social_lstm``: the zoo drops the neighbour rows that no sample of the batch observes, embeds the social tensor
from its occupied cells and, where most rows are padding, runs only the present agents' rows through the LSTM
cell (`scgan_zoo.models.layers.masked_lstm_step`). References: ``previous`` (every row through the cell, the zoo before that) and
``dense`` (every neighbour row, the full ``[B, A, grid^2, H]`` tensor through the embedding).
``social_gan_20vp20`` (pool-once decoder): the pooling module run for the target alone, against ``dense`` (it
run for every agent, ``B A^2`` pairs, every row through the cells). A step is the training loss forward + backward (``--mode train``: Social-LSTM's ``nll``,
Social-GAN's 20 samples) or 20 samples per target without gradient (``--mode sample``, the evaluation's work).

Prints JSON: seconds per step for each path, the speed-ups, and the largest difference of the step values
(losses, or the samples' coordinate sums: the paths compute the same function with the same noise; the
dense Social-LSTM's noise differs in sample mode, as it keeps the padding rows).

``--mode fit`` times the real training iteration: ``trainer.fit`` of the task a config builds
(``--config``, default the model's ETH/UCY one) over ``--batches`` preloaded training batches (``--batch-by
window``: sgan's batches of ``--batch-size`` whole windows), each batch's wall time from a callback (the
first, warm-up, left out of the means). It reports s/iteration, samples/s and the core-hours of the released
budget from the process CPU time (``--budget-iterations`` 9012 iterations of 64 windows, sgan's for SGAN-20VP-20; Social-LSTM given as
many training windows: at 64 pedestrians a batch that is ``9012 * 64 * pedestrians per window / 64``
iterations), the same for each reference path on the same batches from the same initial weights (``fit``
references: ``per_sample_encoding``, every sample's agents encoded, for Social-GAN; ``indexed_blocks`` (the
social embedding's weight indexed per cell), ``previous`` / ``dense`` for Social-LSTM), with the largest parameter difference after the iterations (the paths train the same
function; float rounding only), and with ``--profile`` the operators that took the most time (in one more,
untimed, run: the profiler's overhead stays out of the timings)::

    python -m benchmarks.bench_social --mode fit --model social_gan_20vp20_released --data /tmp/eth_ucy/eth \
        --batch-by window --batches 6 --threads 1 --profile
"""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
from unittest import mock

import torch
import torch.nn.functional as F

from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.models import social_gan, social_lstm
from scgan_zoo.models.social_gan import PoolHiddenNet, SocialGANGenerator, social_gan_20vp20
from scgan_zoo.models.social_lstm import SocialLSTM

CONFIGS = {"social_lstm": "configs/models/social_lstm_eth_ucy.yaml",
           "social_gan_20vp20": "configs/models/social_gan_20vp20.yaml",
           "social_gan_20vp20_released": "configs/models/social_gan_20vp20_released.yaml",
           "social_lstm_joint": "configs/models/social_lstm_eth_ucy_joint.yaml"}
RELEASED_ITERATIONS, RELEASED_WINDOWS_PER_BATCH = 9012, 64  # sgan's SGAN-20VP-20 budget: iterations of 64 windows


def dense_agent_tracks(batch):
    """`social_agents.agent_tracks` without dropping the padding rows."""
    hist, hist_valid, nbrs, nbrs_valid = batch.history, batch.history_valid, batch.neighbors, batch.neighbors_valid
    pos = torch.cat((hist[:, None, :, :2], nbrs[..., :2]), dim=1)
    valid = torch.cat((hist_valid[:, None], nbrs_valid), dim=1)
    return torch.where(valid[..., None], pos, torch.zeros_like(pos)), valid


def every_row_lstm_step(cell, x, h, c, update):
    """`layers.masked_lstm_step` with every row (padding included) through the cell."""
    lead = x.shape[:-1]
    h_new, c_new = cell(x.reshape(-1, x.shape[-1]), (h.reshape(-1, h.shape[-1]), c.reshape(-1, c.shape[-1])))
    u = update[..., None]
    return torch.where(u, h_new.view(*lead, -1), h), torch.where(u, c_new.view(*lead, -1), c)


def dense_step(self, vel, pos, present, update, h, c):
    """`SocialLSTM._step` with the dense social tensor and every row through the cell."""
    pooled = social_lstm.social_tensor(pos, h, present, self.neighborhood_size, self.grid_size)
    x = torch.cat((F.relu(self.input_embedding(vel)), F.relu(self.tensor_embedding(pooled.flatten(2)))), dim=-1)
    return every_row_lstm_step(self.cell, x, h, c, update)


_pool_forward = PoolHiddenNet.forward


def dense_pool(self, hidden, pos, present, queries=None):
    """`PoolHiddenNet.forward` for every agent, then the asked rows kept."""
    return _pool_forward(self, hidden, pos, present)[:, : queries or hidden.shape[1]]


class IndexedBlocks:
    """`social_lstm.cell_blocks` as before: each cell's block indexed from the weight (``weight[:, c]``)."""

    def __init__(self, weight: torch.Tensor) -> None:
        self.weight = weight

    def __getitem__(self, c: int) -> torch.Tensor:
        return self.weight[:, c]


FIT_REFERENCES = {
    "social_gan": {
        "per_sample_encoding": (mock.patch.object(SocialGANGenerator, "window_members", lambda self, batch: None),),
    },
    "social_lstm": {
        "indexed_blocks": (mock.patch.object(social_lstm, "cell_blocks", lambda w: IndexedBlocks(w)),),
        "previous": (mock.patch.object(social_lstm, "masked_lstm_step", every_row_lstm_step),),
        "dense": (mock.patch.object(social_lstm, "agent_tracks", dense_agent_tracks),
                  mock.patch.object(SocialLSTM, "_step", dense_step)),
    },
}


class _Batches:
    """Preloaded batches as a training loader (one pass)."""

    def __init__(self, batches: list) -> None:
        self.batches = batches

    def __iter__(self):
        return iter(self.batches)

    def __len__(self) -> int:
        return len(self.batches)


def fit_iterations(config: str, data: str, batches: list, threads: int, profile: bool) -> dict:
    """``trainer.fit`` of ``config``'s task over ``batches`` (one iteration each): per-iteration seconds, the
    final parameters and, with ``profile``, the operators with the most self CPU time."""
    from lightning.pytorch.callbacks import Callback

    from benchmarks.common import make_cli

    args = ["--config", config, "--data.root", data, "--trainer.logger", "false", "--trainer.callbacks", "[]",
            "--trainer.accelerator", "cpu", "--trainer.devices", "1", "--trainer.strategy", "auto",
            "--trainer.enable_progress_bar", "false", "--trainer.enable_model_summary", "false",
            "--trainer.max_steps", str(len(batches)), "--trainer.limit_val_batches", "0",
            "--trainer.num_sanity_val_steps", "0", "--trainer.val_check_interval", "null",
            "--trainer.default_root_dir", tempfile.mkdtemp(prefix="bench_social_"), "--data.num_workers", "0"]
    cli = make_cli(args, threads)
    times: list[float] = []
    cpu: list[float] = []

    class Timer(Callback):
        def on_train_batch_start(self, *_: object) -> None:
            self.t0, self.c0 = time.perf_counter(), time.process_time()

        def on_train_batch_end(self, *_: object) -> None:
            times.append(time.perf_counter() - self.t0)
            cpu.append(time.process_time() - self.c0)

    cli.trainer.callbacks.append(Timer())
    top = None
    if profile:
        from torch.profiler import ProfilerActivity
        from torch.profiler import profile as torch_profile

        with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
            cli.trainer.fit(cli.model, train_dataloaders=_Batches(batches))
        events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)[:15]
        total = sum(e.self_cpu_time_total for e in prof.key_averages())
        top = [{"op": e.key, "self_s": round(e.self_cpu_time_total / 1e6, 3), "share": round(e.self_cpu_time_total / total, 3),
                "calls": e.count} for e in events]
    else:
        cli.trainer.fit(cli.model, train_dataloaders=_Batches(batches))
    params = {k: v.detach().clone() for k, v in cli.model.model.state_dict().items()}
    return {"times": times, "cpu": cpu, "params": params, "top_ops": top}


def fit_report(a: argparse.Namespace) -> dict:
    """``--mode fit``: the training iteration of the zoo's path and the references (module docstring)."""
    from scgan_zoo.data.stream import count_windows

    config = a.config or CONFIGS[a.model]
    family = "social_lstm" if a.model.startswith("social_lstm") else "social_gan"
    dm = TrajectoryDataModule(root=a.data, batch_size=a.batch_size, num_workers=0, shuffle_buffer=a.shuffle_buffer,
                              seed=0, batch_by=a.batch_by)
    t0 = time.perf_counter()
    batches = [b.to_float() for _, b in zip(range(a.batches), dm.train_dataloader(), strict=False)]
    load_s = time.perf_counter() - t0
    urls, counts = dm._split_urls("train")
    windows = sum(count_windows(u) for u in urls)
    per_window = sum(counts) / windows  # pedestrians (samples) per training window
    samples = [len(b) for b in batches]
    measured = slice(1, None) if len(batches) > 1 else slice(None)  # the first iteration warms up
    budget_windows = a.budget_iterations * RELEASED_WINDOWS_PER_BATCH
    # iterations that see the released budget's windows: batch_size windows a batch, or batch_size pedestrians
    iterations = budget_windows / a.batch_size if a.batch_by == "window" else budget_windows * per_window / a.batch_size
    result: dict = {
        "model": a.model, "config": config, "mode": "fit", "data": a.data, "batch_by": a.batch_by,
        "batch_size": a.batch_size, "threads": a.threads, "batches": len(batches), "samples_per_batch": samples,
        "train_samples": sum(counts), "train_windows": windows, "pedestrians_per_window": round(per_window, 2),
        "budget": f"{a.budget_iterations} iterations of {RELEASED_WINDOWS_PER_BATCH} windows = {budget_windows} windows",
        "budget_iterations_at_this_batch": round(iterations), "load_s": round(load_s, 1),
        "note": "shared machine: wall times are noisy (other processes wait for the cores too); the core-hours and "
                "speed-ups are from the process CPU time (one thread), the wall-time figures beside them",
    }

    def summary(run: dict) -> dict:
        t, c = run["times"][measured], run["cpu"][measured]
        s_iter, cpu_iter = sum(t) / len(t), sum(c) / len(c)
        # core-hours from the process's CPU time (on a shared machine the wall time also counts the waits for a
        # core; at one thread the CPU time is the work), the wall-time figure beside it
        return {"s_per_iteration": round(s_iter, 3), "s_per_iteration_each": [round(x, 3) for x in run["times"]],
                "cpu_s_per_iteration": round(cpu_iter, 4), "cpu_s_per_iteration_each": [round(x, 4) for x in run["cpu"]],
                "samples_per_s": round(sum(samples[measured]) / sum(t), 1),
                "samples_per_cpu_s": round(sum(samples[measured]) / sum(c), 1),
                "budget_core_hours": round(cpu_iter * iterations / 3600, 2),
                "budget_hours_wall": round(s_iter * iterations / 3600, 2)}

    zoo = fit_iterations(config, a.data, batches, a.threads, profile=False)
    result["zoo"] = summary(zoo)
    refs = FIT_REFERENCES[family]
    for name in a.references if a.references is not None else refs:
        with contextlib.ExitStack() as stack:
            for patch in refs[name]:
                stack.enter_context(patch)
            ref = fit_iterations(config, a.data, batches, a.threads, profile=False)
        result[name] = summary(ref)
        result[name]["speedup_of_zoo"] = round(result[name]["cpu_s_per_iteration"] / result["zoo"]["cpu_s_per_iteration"], 2)
        result[name]["speedup_of_zoo_wall"] = round(result[name]["s_per_iteration"] / result["zoo"]["s_per_iteration"], 2)
        result[name]["max_parameter_difference"] = max(
            float((zoo["params"][k] - v).abs().max()) for k, v in ref["params"].items() if v.is_floating_point())
    if a.profile:
        result["zoo_top_ops"] = fit_iterations(config, a.data, batches, a.threads, profile=True)["top_ops"]
    return result


def time_steps(step_fn, model: torch.nn.Module, batches: list, repeats: int) -> tuple[float, list[float]]:
    values, t0 = [], time.perf_counter()
    for _ in range(repeats):
        for i, b in enumerate(batches):
            torch.manual_seed(i)  # the same noise for every path
            values.append(step_fn(model, b))
    return (time.perf_counter() - t0) / (repeats * len(batches)), values


def train_step(loss_fn):
    def step(model, batch) -> float:
        model.zero_grad()
        loss = loss_fn(model, batch)
        loss.backward()
        return float(loss.detach())
    return step


def sample_step(model, batch) -> float:
    """The evaluation's work: 20 samples per target, no gradient; the value is their coordinate sum."""
    with torch.no_grad():
        sampler = model.generator if hasattr(model, "generator") else model
        return float(sampler(batch, num_samples=20).double().sum())


def lstm_loss(model, batch):
    return model.nll(batch)


def gan_loss(model, batch):
    samples = model.generator(batch, num_samples=20)
    valid = batch.future_valid[:, None, :, None].to(samples.dtype)
    return (((samples - batch.future[:, None]) ** 2) * valid).mean()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="a dataset root (e.g. one converted ETH/UCY scene)")
    p.add_argument("--split", choices=("train", "val", "test"), default="train")
    p.add_argument("--batches", type=int, default=3)
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--neighborhood-size", type=float, default=2.0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--model", choices=tuple(CONFIGS), default="social_lstm")
    p.add_argument("--mode", choices=("train", "sample", "fit"), default="train",
                   help="train: the loss forward + backward; sample: 20 samples per target without gradient "
                        "(evaluation); fit: the task's training iteration (module docstring)")
    p.add_argument("--references", nargs="*", default=None,
                   choices=("previous", "dense", "per_sample_encoding", "indexed_blocks"),
                   help="the paths to time against the zoo's (default: all of the model's)")
    p.add_argument("--config", default=None, help="fit: the config (default: the model's ETH/UCY config)")
    p.add_argument("--batch-by", choices=("sample", "window"), default="sample",
                   help="fit: batches of --batch-size pedestrians or of --batch-size whole windows (sgan's)")
    p.add_argument("--shuffle-buffer", type=int, default=2000, help="fit: the loader's shuffle buffer")
    p.add_argument("--budget-iterations", type=int, default=RELEASED_ITERATIONS,
                   help="fit: the released budget, iterations of 64 windows (SGAN-20VP-20: 9012)")
    p.add_argument("--profile", action="store_true", help="fit: also list the operators that took the most time")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    if a.mode == "fit":
        print(json.dumps(fit_report(a), indent=2))
        return
    if a.model in ("social_gan_20vp20_released", "social_lstm_joint"):
        p.error(f"--model {a.model}: only with --mode fit")
    dm = TrajectoryDataModule(root=a.data, batch_size=a.batch_size, num_workers=0, shuffle_buffer=2000, seed=0)
    loader = {"train": dm.train_dataloader, "val": dm.val_dataloader, "test": dm.test_dataloader}[a.split]()
    batches = [b for _, b in zip(range(a.batches), loader, strict=False)]  # the loader is longer
    torch.manual_seed(0)
    layout = batches[0].time_layout
    if a.model == "social_lstm":
        model, loss_fn = SocialLSTM(neighborhood_size=a.neighborhood_size, time_layout=layout), lstm_loss
        references = {
            "previous": (mock.patch.object(social_lstm, "masked_lstm_step", every_row_lstm_step),),
            "dense": (mock.patch.object(social_lstm, "agent_tracks", dense_agent_tracks),
                      mock.patch.object(SocialLSTM, "_step", dense_step)),
        }
    else:
        model, loss_fn = social_gan_20vp20(time_layout=layout), gan_loss
        references = {"dense": (mock.patch.object(social_gan, "masked_lstm_step", every_row_lstm_step),
                                mock.patch.object(PoolHiddenNet, "forward", dense_pool))}
    step_fn = train_step(loss_fn) if a.mode == "train" else sample_step
    zoo_s, zoo_values = time_steps(step_fn, model, batches, a.repeats)
    result = {
        "model": a.model, "mode": a.mode, "data": a.data, "split": a.split, "batches": len(batches),
        "batch_size": a.batch_size, "threads": a.threads, "neighbor_rows": int(batches[0].neighbors.shape[1]),
        "observed_rows_per_batch": [int(b.neighbors_valid.any(2).any(0).sum()) for b in batches],
        "zoo_s_per_step": round(zoo_s, 3),
    }
    for name in a.references or references:
        with contextlib.ExitStack() as stack:
            for patch in references[name]:
                stack.enter_context(patch)
            ref_s, ref_values = time_steps(step_fn, model, batches, a.repeats)
        result[f"{name}_s_per_step"] = round(ref_s, 3)
        result[f"speedup_over_{name}"] = round(ref_s / zoo_s, 2)
        # the dense Social-LSTM keeps the padding rows, so its noise differs: its samples are not comparable
        comparable = a.mode == "train" or not (a.model == "social_lstm" and name == "dense")
        result[f"max_value_difference_{name}"] = (
            max(abs(x - y) for x, y in zip(zoo_values, ref_values, strict=True)) if comparable else None
        )
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
