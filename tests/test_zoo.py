import dataclasses

import lightning
import pytest
import torch

from scgan_zoo import zoo
from scgan_zoo.models import create_model
from scgan_zoo.tasks import TrajectoryGAN
from tests.conftest import TINY_RASTER, random_batch

TINY = dict(height=TINY_RASTER.height, width=TINY_RASTER.width, resolution=TINY_RASTER.resolution,
            origin=TINY_RASTER.origin, noise_dim=4, backbone="mobilenetv3_small_050",
            generator_history_hidden=(8,), generator_decoder_hidden=(8,), critic_base_channels=4,
            critic_num_blocks=2, critic_state_channels=2)


@pytest.fixture
def exported(tmp_path, monkeypatch):
    task = TrajectoryGAN(model="scgan", model_kwargs=TINY)
    ckpt = tmp_path / "train.ckpt"
    torch.save({"state_dict": task.state_dict(), "hyper_parameters": dict(task.hparams),
                "pytorch-lightning_version": lightning.__version__, "optimizer_states": [{"big": 1}]}, ckpt)
    weights = tmp_path / "weights"
    digest = zoo.export_checkpoint(ckpt, weights / "scgan.tiny.ckpt")
    cfg = zoo.PretrainedCfg(name="scgan.tiny", file="scgan.tiny.ckpt", sha256=digest,
                            task="scgan_zoo.tasks.TrajectoryGAN", trained_on="nothing (test)",
                            config="-", generator_steps=0)
    monkeypatch.setitem(zoo.PRETRAINED, cfg.name, cfg)
    monkeypatch.setenv("SCGAN_ZOO_WEIGHTS", str(weights))
    return task, cfg, weights / cfg.file


def test_export_strips_optimizer_state_and_loads_verified(exported):
    task, cfg, path = exported
    assert "optimizer_states" not in torch.load(path, weights_only=False)
    assert not list(path.parent.glob("*.tmp"))
    loaded = zoo.load_pretrained(cfg.name)
    assert not loaded.training
    for (k, a), (_, b) in zip(task.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert loaded(random_batch(2), num_samples=3).shape == (2, 3, 8, 2)
    assert cfg.name in zoo.list_pretrained("scgan") and zoo.list_pretrained("gan_no_scene") == []


def test_corrupt_or_missing_file_is_refused(exported, monkeypatch):
    _, cfg, path = exported
    path.write_bytes(path.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(ValueError, match="SHA-256"):
        zoo.load_pretrained(cfg.name)
    monkeypatch.setitem(zoo.PRETRAINED, cfg.name, dataclasses.replace(cfg, file="absent.ckpt"))
    with pytest.raises(FileNotFoundError, match="absent.ckpt"):
        zoo.load_pretrained(cfg.name)
    with pytest.raises(ValueError, match="unknown pretrained"):
        zoo.load_pretrained("scgan.nope")
    with pytest.raises(ValueError, match="not a registered model"):
        zoo.register_pretrained(dataclasses.replace(cfg, name="nomodel.x"))


@pytest.mark.parametrize("name", zoo.list_pretrained())
def test_shipped_checkpoints_load_and_match_their_card(name):
    cfg = zoo.PRETRAINED[name]
    task = zoo.load_pretrained(name)
    layout = task.model.time_layout  # raster models also carry their raster geometry; the social ones none
    batch = random_batch(2, raster=getattr(task.model, "geometry", TINY_RASTER), layout=layout)
    with torch.no_grad():
        assert task(batch, num_samples=20).shape == (2, 20, layout.future_steps, 2)
    assert cfg.generator_steps > 0 and cfg.metrics


@pytest.mark.parametrize("name", zoo.list_pretrained())
def test_create_model_with_pretrained_gives_the_checkpoints_network(name):
    model, tag = name.split(".", 1)
    net = create_model(model, pretrained=tag)
    assert not net.training
    reference = zoo.load_pretrained(name).model.state_dict()
    assert net.state_dict().keys() == reference.keys()
    assert all(torch.equal(v, reference[k]) for k, v in net.state_dict().items())
    again = create_model(name, pretrained=True)
    assert all(torch.equal(v, reference[k]) for k, v in again.state_dict().items())


def test_create_model_pretrained_errors():
    name = zoo.list_pretrained()[0]
    model, tag = name.split(".", 1)
    with pytest.raises(ValueError, match="pass pretrained=True"):
        create_model(name)
    with pytest.raises(ValueError, match="give the tag once"):
        create_model(name, pretrained=tag)
    with pytest.raises(ValueError, match="needs a '<model>.<tag>' name"):
        create_model(model, pretrained=True)
    with pytest.raises(ValueError, match="the architecture is the checkpoint's"):
        create_model(model, pretrained=tag, noise_dim=3)
    with pytest.raises(ValueError, match="unknown pretrained checkpoint"):
        create_model(model, pretrained="no_such_tag")


def test_names_in_the_docs_are_registered():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for text in (zoo.__doc__, readme):
        for name in re.findall(r"load_pretrained\(\"([^\"]+)\"\)", text):
            assert name in zoo.PRETRAINED, name
