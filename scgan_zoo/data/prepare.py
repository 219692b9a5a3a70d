"""The synthetic dataset a folder should hold: reuse it, finish it, or regenerate it (`ensure_synthetic_dataset`).

`scgan_zoo.data.datamodule.TrajectoryDataModule.prepare_data` (with ``synthetic`` set) calls it. What it
finds at ``root/manifest.json`` decides (`synthetic_dataset_state`):

* ``"missing"``: no manifest; the dataset is written there (a write interrupted earlier resumes).
* ``"current"``: a scgan_zoo synthetic dataset of the asked world (its manifest's ``source.world_version`` and
  ``source.world_config`` are what this version writes for the asked ``world``): reused when complete,
  finished when not (as before world versions were recorded).
* ``"stale"``: a synthetic dataset of another world (another version, another config, or none recorded:
  written before world versions were): regenerated. A world option its manifest does not name counts as at
  its default (an option added without a version bump leaves the world as it was while off). The new dataset is written into ``.<name>.regenerating``
  beside ``root`` (resumable like any write), then swapped in by two renames and the old one removed. Only
  a folder that holds nothing but a dataset's own files (`foreign_entries`) is ever removed; anything else
  there is refused before any work, naming it.
* ``"other_source"``: a scgan_zoo dataset of another source (Argoverse 2, ...): used as it is when complete
  (``synthetic`` only says what to write where there is no dataset), refused when unfinished.

A manifest that is not JSON, or not a scgan_zoo manifest (no ``source.kind``), is refused naming the file.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

from scgan_zoo.data import build
from scgan_zoo.data.build import SynthDatasetConfig
from scgan_zoo.data.manifest import plan_info

STATES = ("missing", "current", "stale", "other_source")

_DATASET_FILES = {"manifest.json", "plan.json"}
_DATASET_FOLDERS = {"train", "val", "test", "partitions"}
_TEMP = r"\..+\.\d+\.tmp"  # `scgan_zoo.io.temp_path`
_FOLDER_FILE = {"partitions": re.compile(rf"^(part-\d+-of-\d+\.json|{_TEMP})$")}
_SHARD_FILE = re.compile(rf"^(shard-\d{{6}}\.(tar|json)|{_TEMP})$")
_TOP_TEMP = re.compile(rf"^{_TEMP}$")


def load_manifest(path: Path) -> dict[str, Any]:
    """The JSON of a scgan_zoo manifest at ``path``; a ValueError naming the file when it is not JSON or not
    a scgan_zoo manifest (an object with ``source.kind``)."""
    try:
        m = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: corrupt manifest: {e}") from e
    if not isinstance(m, dict) or not isinstance(m.get("source"), dict) or "kind" not in m["source"]:
        raise ValueError(f"{path}: not a scgan_zoo dataset manifest (no source.kind); nothing there is changed: "
                         "choose another data root, or move that folder away")
    return m


def world_difference(source: dict[str, Any], config: SynthDatasetConfig) -> str | None:
    """Why the synthetic dataset whose manifest ``source`` this is is not of the world ``config`` asks for
    (its world version or world config), or None when it is."""
    want = config.source_info()
    have = source.get("world_version")
    if have is None:
        return f"it records no world version (written before versions were; this version writes world {want['world_version']})"
    if have != want["world_version"]:
        return f"it is of world version {have}, this version writes {want['world_version']}"
    old, new = source.get("world_config") or {}, want["world_config"]
    # An option added later without a version bump leaves the world as it was while at its default, so a
    # manifest written before it (without its key) is of the same world as long as it is at that default.
    defaults = _world_defaults()
    changed = sorted(k for k in set(old) | set(new)
                     if old.get(k, defaults.get(k)) != new.get(k) or (k in old and k not in new))
    if changed:
        return f"its world config differs in {', '.join(changed)}"
    return None


def _world_defaults() -> dict[str, Any]:
    """What a manifest that does not name an option meant by it: the option's value when it was added. Every
    option was added off; version 3 switched on those of `WORLD_V2_OPTIONS`, so their version 2 values count."""
    from scgan_zoo.sources.synthetic import WORLD_V2_OPTIONS, SyntheticWorldConfig

    return SyntheticWorldConfig(**WORLD_V2_OPTIONS).to_dict()


def synthetic_dataset_state(root: Path, config: SynthDatasetConfig) -> tuple[str, str | None]:
    """``(state, why)``: what ``root`` holds against the synthetic dataset ``config`` (see the module
    docstring for the `STATES`); ``why`` says how a stale dataset differs."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        return "missing", None
    source = load_manifest(path)["source"]
    if source["kind"] != "synthetic":
        return "other_source", None
    why = world_difference(source, config)
    return ("current", None) if why is None else ("stale", why)


def foreign_entries(folder: Path) -> list[Path]:
    """What in ``folder`` is not part of a dataset the zoo wrote (manifest, plan, shards and their records,
    partition records, temporary files of atomic writes), sorted."""
    found = []
    for p in sorted(Path(folder).iterdir()):
        if p.is_file() and (p.name in _DATASET_FILES or _TOP_TEMP.match(p.name)):
            continue
        if p.is_dir() and not p.is_symlink() and p.name in _DATASET_FOLDERS:
            pattern = _FOLDER_FILE.get(p.name, _SHARD_FILE)
            found += [q for q in sorted(p.iterdir()) if not (q.is_file() and not q.is_symlink() and pattern.match(q.name))]
            continue
        found.append(p)
    return found


def _remove_dataset(folder: Path) -> None:
    """Delete a folder that holds only a dataset's own files; refuse (naming them) anything else."""
    extra = foreign_entries(folder)
    if extra:
        names = ", ".join(str(p) for p in extra[:5]) + (" ..." if len(extra) > 5 else "")
        raise ValueError(f"{folder}: holds files that are not part of a scgan_zoo dataset ({names}); it is not "
                         "removed: move them away, or choose another data root")
    shutil.rmtree(folder)


def _matches(folder: Path, config: SynthDatasetConfig) -> bool:
    """Whether ``folder`` holds (part of) the very dataset ``config`` writes (same source, layout, schema)."""
    path = folder / "manifest.json"
    if not path.is_file():
        return False
    m = load_manifest(path)
    want = json.loads(json.dumps(plan_info(config.source_info(), build.synthetic_write_config(config))))
    return {k: m.get(k) for k in want} == want


def ensure_synthetic_dataset(root: Path, config: SynthDatasetConfig,
                             say: Callable[[str], None] = print) -> str:
    """Make ``root`` hold the synthetic dataset ``config`` asks for (see the module docstring); returns the
    state it found (`STATES`). Progress and decisions go to ``say``."""
    root = Path(root).absolute()
    staging = root.with_name(f".{root.name}.regenerating")
    replaced = root.with_name(f".{root.name}.replaced")
    state, why = synthetic_dataset_state(root, config)
    if state == "missing" and staging.is_dir() and (not root.exists() or not any(root.iterdir())) \
            and _matches(staging, config):
        # a regeneration stopped between its two renames: finish the swap
        say(f"{root}: finishing the replacement of a stale synthetic dataset by {staging}")
        os.rename(staging, root)
        state, why = synthetic_dataset_state(root, config)
    if replaced.is_dir():
        _remove_dataset(replaced)
    if state == "other_source":
        manifest = load_manifest(root / "manifest.json")
        if not manifest.get("complete"):
            raise ValueError(f"{root / 'manifest.json'}: an unfinished {manifest['source']['kind']} dataset is there; "
                             "finish it with the `data` command that began it, or choose another data root")
        return state
    if state == "current":
        if not load_manifest(root / "manifest.json").get("complete"):
            say(f"{root}: finishing the synthetic dataset begun there")
            build.write_synthetic_dataset(root, config, progress=say)
        return state
    if state == "missing":
        # Printed, not logged: a first run spends this time before any progress bar appears.
        info = config.source_info()
        options = f", world options {info['world']}" if info["world"] else ""
        say(f"No dataset at {root}: writing the synthetic one ({info['scenes']} scenes, seed {info['seed']}, "
            f"world version {info['world_version']}{options})")
        build.write_synthetic_dataset(root, config, progress=say)
        return state
    # stale: refuse before any work if the old folder could not be removed
    extra = foreign_entries(root)
    if extra:
        _remove_dataset(root)  # raises, naming them
    say(f"{root} holds a synthetic dataset of another world ({why}): regenerating it into {staging}, then "
        "replacing it")
    if staging.exists() and not _matches(staging, config):  # (a foreign manifest there is refused, naming it)
        _remove_dataset(staging)  # an earlier regeneration towards another config
    build.write_synthetic_dataset(staging, config, progress=say)
    os.rename(root, replaced)
    os.rename(staging, root)
    _remove_dataset(replaced)
    return state
