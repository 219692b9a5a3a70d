"""Command line: ``python -m scgan_zoo {fit,validate,test,predict}`` (LightningCLI) and ``data ...``.

The training commands are one `LightningCLI` call bound to `scgan_zoo.tasks.ForecastTask`: the model is
any of its subclasses given by ``class_path`` in the config (``scgan_zoo.tasks.TrajectoryGAN``,
``scgan_zoo.tasks.SocialLSTMTask``, ``scgan_zoo.tasks.ForecastEvaluation``),
the data is `TrajectoryDataModule`. ``data synth`` / ``data av2`` / ``data ethucy`` / ``data interaction`` write
WebDataset shards; ``score`` scores an Argoverse 2 submission file.
"""

from __future__ import annotations

import logging
import sys
import warnings
from pathlib import Path
from typing import Any

import yaml
from jsonargparse import ActionConfigFile, ArgumentParser, Namespace

from scgan_zoo.checks import command_errors

DATA_HELP = ("Write datasets as WebDataset shards: `data synth` (built-in synthetic world), `data av2` (Argoverse 2), "
             "`data ethucy` (ETH/UCY pedestrians), `data interaction` (INTERACTION, Lanelet2 maps).")


def _data_parser() -> ArgumentParser:
    parser = ArgumentParser(prog="python -m scgan_zoo data", description=DATA_HELP)
    sub = parser.add_subcommands(dest="source")

    synth = ArgumentParser(description="Generate the built-in synthetic world and write its samples as shards "
                           "(deterministic from --seed; resumable: rerun the same command after a kill).")
    synth.add_argument("--config", action=ActionConfigFile)
    synth.add_argument("--out", type=Path, required=True, help="output folder (manifest.json, train/val/test shards)")
    from scgan_zoo.data.build import SynthDatasetConfig

    synth.add_class_arguments(SynthDatasetConfig, nested_key=None, skip={"world"}, as_group=False)
    synth.add_argument("--world", type=dict, default={}, help="SyntheticWorldConfig overrides, e.g. {num_vehicles: [10, 20]}")
    sub.add_subcommand("synth", synth, help="write the built-in synthetic dataset")

    av2 = ArgumentParser(description="Convert Argoverse 2 motion-forecasting scenarios "
                         "(<scenario_id>/scenario_<id>.parquet + log_map_archive_<id>.json) into shards.")
    av2.add_argument("--config", action=ActionConfigFile)
    av2.add_argument("--root", type=Path, required=True, help="a split folder or the whole dataset (train/val/test)")
    av2.add_argument("--out", type=Path, required=True, help="output folder")
    from scgan_zoo.data.build import Av2DatasetConfig

    av2.add_class_arguments(Av2DatasetConfig, nested_key=None, as_group=False)
    sub.add_subcommand("av2", av2, help="convert Argoverse 2 motion-forecasting scenarios")

    eth = ArgumentParser(description="Convert the ETH/UCY leave-one-out folders (<scene>/{train,val,test}/*.txt) into "
                         "shards of Social-GAN windows; a root holding several scene folders gives OUT/<scene> each.")
    eth.add_argument("--config", action=ActionConfigFile)
    eth.add_argument("--root", type=Path, required=True, help="one scene folder, or the folder of the scene folders")
    eth.add_argument("--out", type=Path, required=True, help="output folder")
    from scgan_zoo.data.build import EthUcyDatasetConfig

    eth.add_class_arguments(EthUcyDatasetConfig, nested_key=None, as_group=False)
    sub.add_subcommand("ethucy", eth, help="convert the ETH/UCY pedestrian benchmark")

    inter = ArgumentParser(description="Convert INTERACTION recordings (recorded_trackfiles/<location>/vehicle_tracks_NNN.csv "
                           "+ pedestrian_tracks_NNN.csv) or the INTERPRET challenge's <location>_{train,val}.csv cases, with "
                           "maps/<location>.osm (Lanelet2), into shards. Needs the extra: pip install -e \".[interaction]\".")
    inter.add_argument("--config", action=ActionConfigFile)
    inter.add_argument("--root", type=Path, required=True, help="the dataset folder (raw release or challenge layout)")
    inter.add_argument("--out", type=Path, required=True, help="output folder")
    from scgan_zoo.data.build import InteractionDatasetConfig

    inter.add_class_arguments(InteractionDatasetConfig, nested_key=None, as_group=False)
    sub.add_subcommand("interaction", inter, help="convert the INTERACTION dataset (Lanelet2 maps)")
    for p in (synth, av2, eth, inter):
        p.add_argument("--partition", type=int, default=None,
                       help="write only partition I of --num_partitions (one scheduler task each; then `data merge`)")
        p.add_argument("--num_partitions", type=int, default=1, help="the number of partitions of the work")
        p.add_argument("--executor", choices=["processes", "ray"], default="processes",
                       help="run the shards as local processes (--workers) or as Ray tasks (pip install 'scgan-zoo[ray]'; "
                            "the cluster from RAY_ADDRESS, else a local Ray)")
    merge = ArgumentParser(description="Check that every partition of a dataset written with --partition is done "
                           "and consistent, and write its manifest.")
    merge.add_argument("--out", type=Path, required=True, help="the dataset folder the partitions wrote")
    sub.add_subcommand("merge", merge, help="finish a dataset written in partitions")
    return parser


def _underscore_options(argv: list[str]) -> list[str]:
    """``--skip-bad`` -> ``--skip_bad``: the data commands accept both spellings of every option."""
    out = []
    for a in argv:
        if a.startswith("--") and "-" in a[2:]:
            name, eq, value = a[2:].partition("=")
            a = "--" + name.replace("-", "_") + eq + value
        out.append(a)
    return out


def data_main(argv: list[str]) -> None:
    parser = _data_parser()
    cfg = parser.parse_args(_underscore_options(argv))
    src = cfg.source
    args = cfg[src].as_dict()
    args.pop("config", None)
    out = Path(args.pop("out"))
    if src == "merge":
        from scgan_zoo.data.manifest import merge_dataset

        manifest = merge_dataset(out)
        print(f"wrote {out / 'manifest.json'}: samples per split "
              f"{({k: v['samples'] for k, v in manifest['splits'].items()})}")
        return
    index, count, executor = args.pop("partition"), args.pop("num_partitions"), args.pop("executor")
    partition = None if index is None and count == 1 else (0 if index is None else index, count)
    if src == "synth":
        from scgan_zoo.data.build import SynthDatasetConfig, write_synthetic_dataset

        manifest = write_synthetic_dataset(out, SynthDatasetConfig(**args), progress=print, partition=partition, executor=executor)
    elif src == "ethucy":
        from scgan_zoo.data.build import EthUcyDatasetConfig, write_eth_ucy_dataset

        root = Path(args.pop("root"))
        config = EthUcyDatasetConfig(**args)
        scenes = [root] if any((root / s).is_dir() for s in ("train", "val", "test")) else sorted(
            p for p in root.iterdir() if p.is_dir() and any((p / s).is_dir() for s in ("train", "val", "test")))
        if not scenes:
            raise FileNotFoundError(f"{root}: neither a scene folder (train/val/test) nor a folder of scene folders")
        for scene in scenes:
            dest = out if scene == root else out / scene.name
            manifest = write_eth_ucy_dataset(scene, dest, config, progress=print, partition=partition, executor=executor)
            _report(dest, manifest)
        return
    elif src == "interaction":
        from scgan_zoo.data.build import InteractionDatasetConfig, write_interaction_dataset

        root = Path(args.pop("root"))
        manifest = write_interaction_dataset(root, out, InteractionDatasetConfig(**args), progress=print,
                                             partition=partition, executor=executor)
    else:
        from scgan_zoo.data.build import Av2DatasetConfig, write_av2_dataset

        root = Path(args.pop("root"))
        manifest = write_av2_dataset(root, out, Av2DatasetConfig(**args), progress=print, partition=partition, executor=executor)
    _report(out, manifest)


def _report(out: Path, manifest: dict[str, Any]) -> None:
    if "partition" in manifest:  # one partition's record: `data merge` writes the manifest
        print(f"wrote partition {manifest['partition']} of {manifest['num_partitions']} into {out} "
              f"({len(manifest['shards'])} shards); when every partition is done: python -m scgan_zoo data merge --out {out}")
        return
    print(f"wrote {out}: samples per split {({k: v['samples'] for k, v in manifest['splits'].items()})}")


class _QuietLightningNotes(logging.Filter):
    """Drops Lightning's advertising tips and the note that our own progress bar replaces the default one
    (`TrajectoryGAN.configure_callbacks`): the first lines a user sees should be about their run."""

    def filter(self, record: logging.LogRecord) -> bool:
        msg = record.getMessage()
        if msg.startswith("\N{ELECTRIC LIGHT BULB} Tip:"):
            return False
        return not (msg.startswith("The following callbacks returned in `LightningModule.configure_callbacks` will "
                                   "override existing callbacks passed to Trainer:") and msg.rstrip().endswith("TQDMProgressBar"))


def _one_process(trainer_cfg: Any) -> bool:
    devices, nodes = trainer_cfg.get("devices"), trainer_cfg.get("num_nodes") or 1
    return str(devices) in ("1", "[0]") and int(nodes) == 1


GEOMETRY_ARGS = ("height", "width", "resolution", "origin")


def link_data_properties(cfg: Any) -> None:
    """Give the model the data's raster geometry and time layout, so a config states them once (in the data
    section, or the dataset's manifest): a model given as ``class_path``/``init_args`` whose ``height``/
    ``width``/``resolution``/``origin`` or ``time_layout`` are None (unset) gets the data's. A model that
    states them keeps them (the task refuses data of another geometry or layout at the first batch)."""
    from scgan_zoo.data.datamodule import dataset_sample_properties

    task_args = cfg.get("model", {}).get("init_args") if hasattr(cfg.get("model"), "get") else None
    spec = task_args.get("model") if task_args is not None else None
    args = spec.get("init_args") if hasattr(spec, "get") else None
    data = cfg.get("data")
    if args is None or data is None:
        return
    fill_geometry = all(k in args for k in GEOMETRY_ARGS) and any(args[k] is None for k in GEOMETRY_ARGS)
    fill_layout = "time_layout" in args and args["time_layout"] is None
    if not (fill_geometry or fill_layout):
        return
    geometry, layout = dataset_sample_properties(data.get("root"), data.get("synthetic"))
    if fill_geometry and geometry is not None:
        values = {"height": geometry.height, "width": geometry.width, "resolution": geometry.resolution,
                  "origin": list(geometry.origin)}
        for k in GEOMETRY_ARGS:
            if args[k] is None:
                args[k] = values[k]
    if fill_layout and layout is not None:
        args["time_layout"] = type(spec)(**layout.to_dict())  # a namespace, as the parser makes for a dataclass


def _namespace(value: Any) -> Any:
    """A config mapping as the parser's nested namespaces (what it makes for a class_path / init_args section)."""
    return Namespace(**{k: _namespace(v) for k, v in value.items()}) if isinstance(value, dict) else value


def link_init_from(cfg: Any) -> None:
    """With ``--model.init_args.init_from NAME_OR_PATH`` the model section becomes the checkpoint's (its class and
    every argument, which `--print_config` shows), so a zoo checkpoint is evaluated, run or fine-tuned by name
    with any model config; the task's own settings stay the config's. The data's raster geometry and time
    layout must be the checkpoint's: a clear error names both otherwise."""
    from scgan_zoo.data.datamodule import dataset_sample_properties
    from scgan_zoo.geometry import RasterGeometry
    from scgan_zoo.models.registry import read_checkpoint
    from scgan_zoo.schema import TimeLayout

    task_args = cfg.get("model", {}).get("init_args") if hasattr(cfg.get("model"), "get") else None
    source = task_args.get("init_from") if task_args is not None else None
    if not source:
        return
    _, hparams = read_checkpoint(source)
    spec = hparams.get("model")
    if isinstance(spec, str):
        task_args["model"], task_args["model_kwargs"] = spec, hparams.get("model_kwargs")
        return
    if not (isinstance(spec, dict) and "class_path" in spec):
        raise ValueError(f"init_from {source}: its hyper-parameters do not say which model it is")
    task_args["model"] = _namespace(spec)
    args, data = spec.get("init_args", {}), cfg.get("data")
    geometry, layout = dataset_sample_properties(data.get("root"), data.get("synthetic")) if data else (None, None)
    if geometry is not None and all(args.get(k) is not None for k in GEOMETRY_ARGS):
        theirs = RasterGeometry(args["height"], args["width"], args["resolution"], tuple(args["origin"]))
        if theirs != geometry:
            raise ValueError(f"init_from {source}: the checkpoint's raster geometry {theirs} is not the data's "
                             f"{geometry}; convert the data with the checkpoint's raster options")
    if layout is not None and isinstance(args.get("time_layout"), dict):
        theirs = TimeLayout.from_dict(args["time_layout"])
        if theirs != layout:
            raise ValueError(f"init_from {source}: the checkpoint's time layout {theirs} is not the data's {layout}; "
                             "convert the data with the checkpoint's layout")


def cli_main(args: list[str] | None = None, run: bool = True):
    """The LightningCLI (fit/validate/test/predict); returns the CLI object."""
    import lightning as L
    from lightning.pytorch.cli import LightningCLI

    from scgan_zoo.data import TrajectoryDataModule

    class ZooCLI(LightningCLI):
        def instantiate_trainer(self, **kwargs: Any) -> L.Trainer:
            # The GAN configs name the strategy DDP needs (unused parameters per loss), so that
            # `--trainer.devices N` just works; with one process DDP is pointless and only prints its set-up.
            cfg = self.config_init[self.subcommand]["trainer"] if self.subcommand else self.config_init["trainer"]
            if _one_process(cfg) and cfg.get("strategy") == "ddp_find_unused_parameters_true":
                kwargs.setdefault("strategy", "auto")
            return super().instantiate_trainer(**kwargs)

        def before_instantiate_classes(self) -> None:
            cfg = self.config[self.subcommand] if self.subcommand else self.config
            link_init_from(cfg)
            link_data_properties(cfg)

        def parse_arguments(self, parser: Any, args: Any) -> None:
            # `--print_config` prints while parsing, before the model is given the data's geometry and time
            # layout; parse without it, fill them in, then print what will actually be used.
            argv = list(sys.argv[1:] if args is None else args)
            flags = [a for a in argv if a.split("=", 1)[0] == "--print_config"]
            if not flags:
                return super().parse_arguments(parser, args)
            super().parse_arguments(parser, [a for a in argv if a not in flags])
            cfg = self.config[self.config.subcommand]
            link_init_from(cfg)
            link_data_properties(cfg)
            skip_none = flags[-1].partition("=")[2] == "skip_null"
            text = parser.dump(self.config, skip_none=skip_none, skip_validation=True)
            section = yaml.safe_load(text)[self.config.subcommand]
            section.pop("config", None)
            print(yaml.safe_dump(section, sort_keys=False), end="")
            raise SystemExit(0)


    # A one-line usage: on a bad value, argparse prints the usage before the error, and the full one
    # (every option of the trainer, model and data) buried the error under ~60 lines.
    sub = {cmd: {"usage": f"python -m scgan_zoo {cmd} --config FILE [--SECTION.KEY VALUE ...]  "
                          f"(every option: python -m scgan_zoo {cmd} --help)"}
           for cmd in ("fit", "validate", "test", "predict")}
    from scgan_zoo.tasks import ForecastTask

    return ZooCLI(
        ForecastTask,
        TrajectoryDataModule,
        subclass_mode_model=True,
        save_config_kwargs={"overwrite": True},
        parser_kwargs={"prog": "python -m scgan_zoo", "description": "scgan_zoo: train, evaluate and run trajectory prediction models "
                       "(SC-GAN and its baselines). Use `python -m scgan_zoo data --help` to write datasets.", **sub},
        args=args,
        run=run,
        auto_configure_optimizers=False,
    )


def quiet_lightning() -> None:
    """For the command line only (a process of its own): drop Lightning's tips and notes that are not about the
    run (`_QuietLightningNotes`) and a deprecation warning Lightning's own code raises under this torch."""
    quiet = _QuietLightningNotes()
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.pytorch"):
        logging.getLogger(name).addFilter(quiet)
    warnings.filterwarnings("ignore", message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
                            module="lightning.pytorch.utilities._pytree")
    # Two warnings that do not apply to the zoo's tasks and loaders: a manual-optimization checkpoint holds
    # the weights after the step (the state we want: between two complete updates), and ShardStream's
    # __len__ is exact per rank and worker (every worker is configured independently).
    warnings.filterwarnings("ignore", message="Using ModelCheckpoint with manual optimization")
    warnings.filterwarnings("ignore", message="Your `IterableDataset` has `__len__` defined")


def score_main(argv: list[str]) -> None:
    """``score --predictions FILE --root DIR``: an Argoverse 2 submission scored against the futures of its
    tracks (leaderboard metrics at K = 1 and 6, printed as JSON with how many scenarios were scored); every
    scenario under DIR must be predicted (``--allow_missing``: a missing one counts as a miss)."""
    import json

    from scgan_zoo.metrics.av2_score import score_submission

    parser = ArgumentParser(prog="python -m scgan_zoo score", description=score_main.__doc__)
    parser.add_argument("--predictions", type=Path, required=True, help="the submission parquet file")
    parser.add_argument("--root", type=Path, required=True, help="the Argoverse 2 folder of its scenarios")
    parser.add_argument("--k", type=int, nargs="+", default=[1, 6], help="numbers of modes scored")
    parser.add_argument("--allow_missing", action="store_true",
                        help="score scenarios of --root without a prediction as misses instead of refusing")
    cfg = parser.parse_args(argv)
    print(json.dumps(score_submission(cfg.predictions, cfg.root, tuple(cfg.k), allow_missing=cfg.allow_missing),
                     indent=2))


def main(argv: list[str] | None = None) -> None:
    """``python -m scgan_zoo``: bad input ends in one line on stderr and exit status 2 (`command_errors`);
    ``--debug`` (anywhere) or ``SCGAN_ZOO_DEBUG=1`` shows the traceback instead."""
    from lightning.fabric.utilities.exceptions import MisconfigurationException

    quiet_lightning()
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    args = [a for a in args if a != "--debug"]
    command = " ".join(["python -m scgan_zoo", *args[:2 if args[:1] == ["data"] else 1]])
    with command_errors(command, debug=debug, extra=(MisconfigurationException,)):
        if args and args[0] == "data":
            data_main(args[1:])
        elif args and args[0] == "score":
            score_main(args[1:])
        elif argv is None:  # LightningCLI reads the process's own arguments (it warns when given both)
            sys.argv[1:] = args
            cli_main(None)
        else:
            cli_main(args)
