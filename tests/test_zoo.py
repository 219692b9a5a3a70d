import dataclasses
import functools
import http.server
import threading

import lightning
import pytest
import torch

from scgan_zoo import zoo
from scgan_zoo.batch import Batch
from scgan_zoo.models import create_model, weights
from scgan_zoo.models.registry import zoo_class
from scgan_zoo.models.weights import read_weights
from scgan_zoo.tasks import TrajectoryGAN
from tests.conftest import TINY_RASTER, random_batch

TINY = dict(height=TINY_RASTER.height, width=TINY_RASTER.width, resolution=TINY_RASTER.resolution,
            origin=TINY_RASTER.origin, noise_dim=4, backbone="mobilenetv3_small_050",
            generator_history_hidden=(8,), generator_decoder_hidden=(8,), critic_base_channels=4,
            critic_num_blocks=2, critic_state_channels=2)


@pytest.fixture
def exported(tmp_path, monkeypatch):
    """A tiny task exported as a zoo file into the cache ($SCGAN_ZOO_HOME/weights), with its entry."""
    task = TrajectoryGAN(model="scgan", model_kwargs=TINY)
    ckpt = tmp_path / "train.ckpt"
    torch.save({"state_dict": task.state_dict(), "hyper_parameters": dict(task.hparams),
                "pytorch-lightning_version": lightning.__version__, "optimizer_states": [{"big": 1}]}, ckpt)
    monkeypatch.setenv("SCGAN_ZOO_HOME", str(tmp_path / "home"))
    path = tmp_path / "home" / "weights" / "scgan.tiny.safetensors"
    digest = zoo.export_checkpoint(ckpt, path, task="scgan_zoo.tasks.TrajectoryGAN")
    cfg = zoo.PretrainedCfg(name="scgan.tiny", sha256=digest, task="scgan_zoo.tasks.TrajectoryGAN",
                            trained_on="nothing (test)", config="-", generator_steps=0)
    monkeypatch.setitem(zoo.PRETRAINED, cfg.name, cfg)
    return task, cfg, path


def test_export_writes_safetensors_with_the_config_and_loads_verified(exported):
    task, cfg, path = exported
    assert cfg.file == "scgan.tiny.safetensors" and path.is_file()
    state, config = read_weights(path)
    assert set(state) == set(task.state_dict())  # no optimizer state
    assert config["task"] == "scgan_zoo.tasks.TrajectoryGAN" and config["hyper_parameters"]["model"] == "scgan"
    assert not list(path.parent.glob("*.tmp"))
    loaded = zoo.load_pretrained(cfg.name)
    assert not loaded.training
    for (k, a), (_, b) in zip(task.state_dict().items(), loaded.state_dict().items(), strict=True):
        assert torch.equal(a, b), k
    assert loaded(random_batch(2), num_samples=3).shape == (2, 3, 8, 2)
    assert cfg.name in zoo.list_pretrained("scgan") and zoo.list_pretrained("gan_no_scene") == []


def test_loading_never_unpickles(exported, tmp_path):
    """A pickle under the zoo's file name is refused as not safetensors (torch.load is never called on it),
    and a config naming a class outside the package is refused before anything is imported."""
    task, cfg, path = exported
    pickled = tmp_path / "pickled.safetensors"
    torch.save({"state_dict": task.state_dict()}, pickled)
    with pytest.raises(ValueError, match="not a zoo weights file"):
        read_weights(pickled)
    with pytest.raises(ValueError, match="not one of scgan_zoo's"):
        zoo_class("os.system", what="test")
    with pytest.raises(ValueError, match="do not name the task class"):
        zoo.export_checkpoint(tmp_path / "train.ckpt", tmp_path / "x.safetensors")


def test_corrupt_or_missing_file_is_refused(exported, monkeypatch):
    _, cfg, path = exported
    path.write_bytes(path.read_bytes()[:-10] + b"0123456789")
    with pytest.raises(ValueError, match="SHA-256"):
        zoo.load_pretrained(cfg.name)
    monkeypatch.setitem(zoo.PRETRAINED, cfg.name, dataclasses.replace(cfg, file="absent.safetensors"))
    with pytest.raises(FileNotFoundError, match="absent.safetensors.*no download URL"):
        zoo.load_pretrained(cfg.name)
    with pytest.raises(ValueError, match="unknown pretrained"):
        zoo.load_pretrained("scgan.nope")
    with pytest.raises(ValueError, match="not a registered model"):
        zoo.register_pretrained(dataclasses.replace(cfg, name="nomodel.x"))


@pytest.fixture
def published(exported, tmp_path, monkeypatch):
    """The exported file moved to a 'server' folder, the cache emptied: the entry must download it."""
    _, cfg, path = exported
    served = tmp_path / "served"
    served.mkdir()
    path.rename(served / cfg.file)
    return cfg, served, path


def _download_and_check(cfg, url, cached):
    cfg = dataclasses.replace(cfg, url=url)
    zoo.PRETRAINED[cfg.name] = cfg
    assert zoo.weights_path(cfg) == cached and cached.is_file()
    assert zoo.sha256_of(cached) == cfg.sha256
    assert zoo.load_pretrained(cfg.name).hparams.model == "scgan"


def test_download_from_a_file_url_into_the_cache_once(published, monkeypatch):
    cfg, served, cached = published
    _download_and_check(cfg, (served / cfg.file).as_uri(), cached)
    (served / cfg.file).unlink()  # a second load reads the cache, not the URL
    assert zoo.weights_path(zoo.PRETRAINED[cfg.name]) == cached


def test_download_over_http_and_a_corrupted_download_is_refused(published):
    cfg, served, cached = published
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(served))
    handler.log_message = lambda *a, **k: None
    with http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler) as server:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            url = f"http://127.0.0.1:{server.server_address[1]}/{cfg.file}"
            good = (served / cfg.file).read_bytes()
            (served / cfg.file).write_bytes(good[:-4] + b"oops")
            with pytest.raises(ValueError, match="does not have the entry's SHA-256.*nothing was kept"):
                zoo.weights_path(dataclasses.replace(cfg, url=url))
            assert not cached.exists() and not list(cached.parent.iterdir())
            (served / cfg.file).write_bytes(good)
            _download_and_check(cfg, url, cached)
        finally:
            server.shutdown()


def test_the_package_file_is_the_fallback_and_the_cache_comes_first(published, monkeypatch):
    cfg, served, cached = published
    monkeypatch.setattr(weights, "PACKAGE_WEIGHTS", served)
    assert zoo.weights_path(cfg) == served / cfg.file
    cached.parent.mkdir(parents=True, exist_ok=True)
    cached.write_bytes((served / cfg.file).read_bytes())
    assert zoo.weights_path(cfg) == cached


def test_cache_dir_follows_torch_hub_conventions(tmp_path, monkeypatch):
    monkeypatch.delenv("SCGAN_ZOO_HOME", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert weights.cache_dir() == tmp_path / "xdg" / "scgan_zoo" / "weights"
    monkeypatch.setenv("SCGAN_ZOO_HOME", str(tmp_path / "home"))
    assert weights.cache_dir() == tmp_path / "home" / "weights"
    monkeypatch.setenv("SCGAN_ZOO_WEIGHTS", "/old")
    with pytest.warns(UserWarning, match="SCGAN_ZOO_WEIGHTS is no longer read"):
        weights.cache_dir()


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


def test_onnx_export_of_a_zoo_entry_matches_pytorch(exported, tmp_path, capsys):
    """`python -m scgan_zoo.zoo onnx NAME --out FILE`: a graph with dynamic B and K that onnxruntime runs on the
    loader's uint8 raster, equal to the PyTorch generator to 1e-4 (checked by the command, and here again)."""
    import json

    import numpy as np
    import onnxruntime

    from scgan_zoo.models.onnx_export import ONNX_OPSET, GeneratorGraph

    _, cfg, _ = exported
    out = tmp_path / "gen.onnx"
    zoo.main(["onnx", cfg.name, "--out", str(out)])
    report = json.loads(capsys.readouterr().out)
    assert report["opset"] == ONNX_OPSET and report["inputs"] == ["raster", "history", "history_valid", "noise"]
    assert report["max_abs_error"] <= 1e-4 and not list(tmp_path.glob("*.tmp"))
    net = create_model(cfg.name, pretrained=True)
    graph = GeneratorGraph(net.generator)
    inputs = graph.example_inputs(net, batch_size=4, samples=20, seed=7)
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    (got,) = session.run(None, {n: x.numpy() for n, x in zip(graph.input_names, inputs, strict=True)})
    batch = Batch(raster=inputs[0], history=inputs[1], history_valid=inputs[2])
    with torch.no_grad():
        want = net.generator(batch, noise=inputs[3]).numpy()
    assert got.shape == (4, 20, 8, 2)
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-4)


def test_onnx_export_refuses_a_generator_it_does_not_cover(tmp_path):
    from scgan_zoo.models.onnx_export import export_onnx

    with pytest.raises(ValueError, match="covers the raster generators.*SocialGANGenerator"):
        export_onnx(create_model("social_gan"), tmp_path / "x.onnx")


def test_init_from_a_name_or_a_file_starts_a_task_from_the_weights(exported, tmp_path):
    """The weights only: a fresh task (other seed, other settings) given init_from has the checkpoint's weights,
    from the zoo name, from the zoo file and from a Lightning checkpoint alike."""
    task, cfg, path = exported
    torch.manual_seed(123)
    for source in (cfg.name, str(path), str(tmp_path / "train.ckpt")):
        fresh = TrajectoryGAN(model="scgan", model_kwargs=TINY, n_critic=5, init_from=source)
        assert fresh.hparams.n_critic == 5 and fresh.hparams.init_from == source
        for k, v in task.model.state_dict().items():
            assert torch.equal(fresh.model.state_dict()[k], v), (source, k)


@pytest.fixture(scope="module")
def adcf7d18(av2_sample, tmp_path_factory):
    """The shared sample's held-out scenario adcf7d18, converted as the transfer benchmark converts it."""
    from scgan_zoo.cli import main

    out = tmp_path_factory.mktemp("av2") / "adcf7d18"
    main(["data", "av2", "--root", str(av2_sample), "--out", str(out), "--split", "list", "--split_scenarios",
          "{test: [adcf7d18]}", "--scenes_per_shard", "1", "--time_stride", "1", "--raster_height", "64",
          "--raster_width", "64", "--raster_resolution", "1.0", "--raster_origin", "[10, 32]", "--field_height", "150",
          "--field_width", "100", "--field_resolution", "1.0", "--field_origin", "[50, 50]"])
    return out


@pytest.mark.parametrize("name", ["scgan.l2_av2_sample_finetuned", "scgan.l2_av2_sample_finetuned_world3"])
def test_the_argoverse_2_checkpoints_reproduce_their_card_on_their_held_out_scenario(name, adcf7d18):
    """An Argoverse 2 checkpoint's card metrics are its file's on the held-out scenario adcf7d18 (the zoo's CPU
    geometry, the paper's time layout)."""
    from scgan_zoo.data import TrajectoryDataModule

    task = zoo.load_pretrained(name)
    dm = TrajectoryDataModule(root=str(adcf7d18), batch_size=32, num_workers=0)
    trainer = lightning.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                                enable_model_summary=False, enable_checkpointing=False)
    (metrics,) = trainer.test(task, datamodule=dm, verbose=False)
    card = zoo.PRETRAINED[name].metrics
    for key in ("l2_mean3_avg", "l2_min20_avg", "ord_mean3_avg", "orfp_mean3_avg"):
        assert metrics[f"test/{key}"] == pytest.approx(card[key], abs=0.006), key
