"""`benchmarks.bench_train`: the profiled step's parts and FLOP count, on a tiny SC-GAN."""

from __future__ import annotations

from pathlib import Path

import yaml

from benchmarks import bench_train
from benchmarks.common import REPO

TINY = dict(noise_dim=4, backbone="mobilenetv3_small_050", generator_history_hidden=[16], generator_decoder_hidden=[32],
            critic_base_channels=4, critic_num_blocks=3, critic_state_channels=4)


def test_profiled_step_has_every_part_of_the_critic_and_generator_steps(tmp_path: Path) -> None:
    cfg = yaml.safe_load((REPO / "configs" / "quickstart.yaml").read_text())
    cfg["model"]["init_args"]["model"]["init_args"].update(TINY)
    cfg["model"]["init_args"]["n_critic"] = 2
    cfg["data"]["synthetic"].update(raster_height=32, raster_width=32, raster_resolution=2.0, raster_origin=[6, 16])
    # not the config's data/quickstart: after the Quickstart that folder holds its 64 x 64 dataset, whose geometry wins
    cfg["data"]["root"] = str(tmp_path / "data")
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    out = bench_train.main(["--config", str(path), "--steps", "1", "--warmup", "0", "--batch-size", "4"])
    assert out["raster"] == [32, 32] and out["training_samples_per_s"] > 0
    prof = out["profile"]
    ms = prof["ms_per_generator_step"]
    for name in ("data", "generator", "critic_condition", "critic_real", "critic_fake", "critic_interpolates",
                 "critic_real.backward", "critic_interpolates.backward", "gradient_penalty.backward", "rasterizer",
                 "generator_step", "critic_for_generator", "generator_step.backward", "optimizer"):
        assert ms.get(name, 0) > 0, name
    assert abs(sum(prof["shares"].values()) - 1) < 2e-3
    assert prof["counted_gflop_per_generator_step"] > 0 and prof["achieved_gflop_per_s"] > 0


def test_cpu_networks_overrides_are_the_tables_networks_and_raster() -> None:
    from benchmarks.paper_tables import CPU_NETWORKS, MODEL_PREFIX

    args = bench_train.cpu_network_args(
        type("A", (), {"cpu_networks": True, "config": REPO / "configs" / "models" / "scgan.yaml"})())
    pairs = dict(zip(args[::2], args[1::2], strict=True))
    for k, v in {**CPU_NETWORKS["SCGAN"], **bench_train.CPU_RASTER}.items():
        assert yaml.safe_load(pairs[MODEL_PREFIX + k]) == v


def test_frozen_critic_gives_the_same_generator_step_and_no_critic_gradients() -> None:
    """The harness's generator step with the critic frozen (as the task's ``toggle_optimizer`` freezes it): the
    generator's gradients and updated weights equal, bit for bit, those of the unfrozen step, the critic gets no
    weight gradients, and every ``requires_grad`` flag comes back as it was (a frozen one stays frozen)."""
    import copy

    import torch

    from scgan_zoo.tasks import TrajectoryGAN
    from tests.conftest import random_batch
    from tests.tasks.test_gan import TINY_SCGAN

    torch.manual_seed(0)
    base = TrajectoryGAN("scgan", model_kwargs=TINY_SCGAN, variety_loss_weight=10.0).train()
    next(base.model.critic.parameters()).requires_grad_(False)  # a flag the caller set must survive
    flags = [p.requires_grad for p in base.model.critic.parameters()]
    batch = random_batch(batch_size=4)
    results = []
    for freeze in (False, True):
        task = copy.deepcopy(base)
        gen_opt = task.configure_optimizers()[0]
        with torch.random.fork_rng(), bench_train.frozen(task.model.critic, enabled=freeze):
            torch.manual_seed(1)
            loss = task.generator_losses(batch).loss
            gen_opt.zero_grad()
            loss.backward()
            grads = [p.grad.clone() for p in task.model.generator.parameters()]
            gen_opt.step()
        critic_grads = [p.grad for p in task.model.critic.parameters()]
        assert [p.requires_grad for p in task.model.critic.parameters()] == flags
        results.append((loss.detach(), grads, task.model.generator.state_dict(), critic_grads))
    (loss0, grads0, state0, critic0), (loss1, grads1, state1, critic1) = results
    assert torch.equal(loss0, loss1)
    assert all(torch.equal(a, b) for a, b in zip(grads0, grads1, strict=True))
    assert all(torch.equal(state0[k], state1[k]) for k in state0)
    assert any(g is not None for g in critic0) and all(g is None for g in critic1)
