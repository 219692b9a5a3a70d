"""The Argoverse 2 challenge end to end on the shared sample laid out as the real dataset (issue 25): one
train, one val and one test scenario (the test one cut to its first 50 steps, with no future rows, as the real
test split; the train one's focal track relabelled a cyclist); ``--targets focal|scored`` conversion, the
training filter, predict -> a submission of every scenario (single- and multi-agent), score on val."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from lightning.pytorch import Trainer

from scgan_zoo.data import TrajectoryDataModule
from scgan_zoo.data.av2_submission import SubmissionError, read_submission
from scgan_zoo.data.build import Av2DatasetConfig, write_av2_dataset
from scgan_zoo.data.manifest import read_manifest, split_eligibility, split_future_observed, split_scenes
from scgan_zoo.geometry import actor_to_world
from scgan_zoo.metrics.av2_score import score_submission
from scgan_zoo.models import ConstantVelocity
from scgan_zoo.schema import AV2_BENCHMARK_LAYOUT
from scgan_zoo.tasks import AV2SubmissionWriter, ForecastEvaluation

SPLITS = ("train", "val", "test")
TINY = dict(history_steps=50, history_dt=0.1, future_steps=60, future_dt=0.1, raster_height=16, raster_width=16,
            raster_resolution=4.0, raster_origin=(4, 8), field_height=40, field_width=40, field_resolution=2.0,
            field_origin=(10, 20), max_neighbors=4)


def make_challenge_tree(sample: Path, out: Path) -> dict[str, str]:
    """The sample's three scenarios as ``out/{train,val,test}/<id>/``: split -> scenario id. The test one keeps
    only its rows of steps 0..49 (``num_timestamps`` 50), the train one's focal track becomes a cyclist."""
    ids = sorted(p.name for p in sample.iterdir() if p.is_dir())
    plan = dict(zip(SPLITS, ids, strict=True))
    for split, sid in plan.items():
        dst = out / split / sid
        dst.mkdir(parents=True)
        shutil.copy(sample / sid / f"log_map_archive_{sid}.json", dst)
        table = pq.read_table(sample / sid / f"scenario_{sid}.parquet")
        if split == "test":
            table = table.filter(pc.less(table["timestep"], 50))
            i = table.schema.get_field_index("num_timestamps")
            table = table.set_column(i, table.schema.field(i), pa.array(np.full(table.num_rows, 50), table.schema.field(i).type))
        if split == "train":
            i = table.schema.get_field_index("object_type")
            focal = pc.equal(table["track_id"], table["focal_track_id"])
            table = table.set_column(i, table.schema.field(i),
                                     pc.if_else(focal, pa.scalar("cyclist", table.schema.field(i).type), table["object_type"]))
        pq.write_table(table, dst / f"scenario_{sid}.parquet")
    return plan


def _targets_of(parquet: Path, min_category: int) -> list[str]:
    """Track ids of category >= ``min_category``, read straight from the file (the reference)."""
    d = pq.read_table(parquet, columns=["track_id", "object_category"]).to_pydict()
    first: dict[str, int] = {}
    for tid, cat in zip(d["track_id"], d["object_category"], strict=True):
        first.setdefault(str(tid), int(cat))
    return [t for t, c in first.items() if c >= min_category]


@pytest.fixture(scope="module")
def challenge(av2_sample, tmp_path_factory):
    """The tree and its conversions with ``--targets focal`` and ``--targets scored`` (tiny rasters)."""
    base = tmp_path_factory.mktemp("av2_challenge")
    plan = make_challenge_tree(av2_sample, base / "av2")
    out = {}
    for targets in ("focal", "scored"):
        out[targets] = base / targets
        write_av2_dataset(base / "av2", out[targets], Av2DatasetConfig(targets=targets, scenes_per_shard=1, **TINY))
    return {"tree": base / "av2", "plan": plan, **out}


def _samples(root: Path, split: str) -> list:
    dm = TrajectoryDataModule(root=str(root), batch_size=64, num_workers=0, predict_split=split)
    return list(dm.predict_dataloader())


def _predict(root: Path, split: str, output_file: Path, **writer_kw) -> None:
    task = ForecastEvaluation(model=ConstantVelocity(time_layout=AV2_BENCHMARK_LAYOUT), predict_samples=8)
    dm = TrajectoryDataModule(root=str(root), batch_size=2, num_workers=0, predict_split=split)
    Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False,
            callbacks=[AV2SubmissionWriter(output_file, k=6, **writer_kw)]).predict(task, datamodule=dm,
                                                                                  return_predictions=False)


def test_focal_conversion_gives_one_sample_per_scenario_in_every_split(challenge) -> None:
    root, plan, tree = challenge["focal"], challenge["plan"], challenge["tree"]
    manifest = read_manifest(root)
    for split in SPLITS:
        assert manifest["splits"][split]["samples"] == 1, split
        assert split_eligibility(manifest, split) == {"rule": "benchmark", "targets": "focal", "step": 49}
        assert split_scenes(root, manifest, split) == ([plan[split]], [])
    assert split_future_observed(manifest, "test") == {"all": 0, "some": 0, "none": 1}
    assert split_future_observed(manifest, "val") == {"all": 1, "some": 0, "none": 0}
    for split in SPLITS:
        (batch,) = _samples(root, split)
        sid = plan[split]
        meta = batch.meta[0]
        d = pq.read_table(tree / split / sid / f"scenario_{sid}.parquet").to_pydict()
        focal = d["focal_track_id"][0]
        rows = {s: (x, y) for tid, s, x, y in zip(d["track_id"], d["timestep"], d["position_x"], d["position_y"],
                                                    strict=True) if tid == focal}
        assert meta["scene_id"] == sid and meta["actor_id"] == focal and meta["timestep"] == 49
        assert meta["object_type"] == ("cyclist" if split == "train" else "vehicle")
        assert batch.history_valid.all()
        np.testing.assert_allclose(meta["origin_world"], rows[49], atol=1e-9)
        if split == "test":  # no future rows in the file: nothing observed, zeros written
            assert not batch.future_valid.any() and not batch.future.any()
        else:  # the future in the actor frame is the file's positions of steps 50..109
            assert batch.future_valid.all()
            world = actor_to_world(batch.future[0].double().numpy(), np.array(meta["origin_world"]), meta["heading_world"])
            np.testing.assert_allclose(world, [rows[s] for s in range(50, 110)], atol=1e-3)


def test_scored_conversion_gives_one_sample_per_scored_track(challenge) -> None:
    root, plan, tree = challenge["scored"], challenge["plan"], challenge["tree"]
    manifest = read_manifest(root)
    for split in SPLITS:
        sid = plan[split]
        expected = _targets_of(tree / split / sid / f"scenario_{sid}.parquet", 2)
        assert split_eligibility(manifest, split)["targets"] == "scored"
        got = [m["actor_id"] for b in _samples(root, split) for m in b.meta]
        assert sorted(got) == sorted(expected) and len(expected) >= 2, split
    assert split_future_observed(manifest, "test")["none"] == manifest["splits"]["test"]["samples"]


def test_predict_writes_every_test_scenario_and_av2_reads_it(challenge, tmp_path) -> None:
    out = tmp_path / "test.parquet"
    _predict(challenge["focal"], "test", out)
    sub = read_submission(out)
    sid = challenge["plan"]["test"]
    assert list(sub) == [sid]
    probs, tracks = sub[sid]
    assert list(tracks) == _targets_of(challenge["tree"] / "test" / sid / f"scenario_{sid}.parquet", 3)
    assert tracks[next(iter(tracks))].shape == (6, 60, 2) and np.isclose(probs.sum(), 1.0)
    assert (np.diff(probs) < 0).all()  # ties separated: every sort gives the same mode order
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission", exc_type=ImportError)
    theirs = submission.ChallengeSubmission.from_parquet(out)
    assert list(theirs.predictions) == [sid]


def test_a_cyclist_focal_track_is_predicted(challenge, tmp_path) -> None:
    out = tmp_path / "train.parquet"
    _predict(challenge["focal"], "train", out)
    assert list(read_submission(out)) == [challenge["plan"]["train"]]


def test_multi_agent_submission_holds_every_scored_track_with_joint_modes(challenge, tmp_path) -> None:
    out = tmp_path / "multi.parquet"
    _predict(challenge["scored"], "test", out)  # agents="auto": the manifest says targets scored
    sid = challenge["plan"]["test"]
    table = pq.read_table(out).to_pydict()
    sub = read_submission(out)
    assert list(sub) == [sid]
    probs, tracks = sub[sid]
    assert sorted(tracks) == sorted(_targets_of(challenge["tree"] / "test" / sid / f"scenario_{sid}.parquet", 2))
    assert (np.diff(probs) < 0).all() and np.isclose(probs.sum(), 1.0)
    # every track's rows carry the scenario's probabilities, one per joint mode
    by_track: dict[str, list[float]] = {}
    for tid, p in zip(table["track_id"], table["probability"], strict=True):
        by_track.setdefault(tid, []).append(p)
    assert all(sorted(v, reverse=True) == sorted(probs.tolist(), reverse=True) for v in by_track.values())
    with pytest.raises(SubmissionError, match="several target tracks"):
        _predict(challenge["scored"], "test", tmp_path / "single.parquet", agents="single")
    submission = pytest.importorskip("av2.datasets.motion_forecasting.eval.submission", exc_type=ImportError)
    theirs = submission.ChallengeSubmission.from_parquet(out)
    their_probs, their_tracks = theirs.predictions[sid]
    np.testing.assert_allclose(their_probs, probs)
    for tid, traj in tracks.items():
        np.testing.assert_allclose(their_tracks[tid], traj)


def test_the_moving_rule_leaves_the_test_split_empty_and_the_writer_names_the_missing_scenario(challenge, tmp_path) -> None:
    """What issue 25 found: ``--targets all`` has no sample of a test scenario (no future); no file is written."""
    root = tmp_path / "all"
    write_av2_dataset(challenge["tree"], root, Av2DatasetConfig(targets="all", scenes_per_shard=1, **TINY))
    manifest = read_manifest(root)
    assert manifest["splits"]["test"]["samples"] == 0 and split_eligibility(manifest, "test")["rule"] == "moving"
    sid = challenge["plan"]["test"]
    with pytest.raises(ValueError, match="split 'test' .* has no samples .*only `data av2 --targets focal`"):
        _predict(root, "test", tmp_path / "none.parquet")  # Lightning would skip an empty loop silently
    assert not (tmp_path / "none.parquet").exists()
    # a split whose scenario has no sample is named by the writer (here: val's shard record lists one more)
    record = root / "val" / "shard-000000.json"
    data = json.loads(record.read_text())
    record.write_text(json.dumps({**data, "scenes": [*data["scenes"], sid]}))
    with pytest.raises(SubmissionError, match=f"1 scenarios of split 'val' of .* missing \\({sid}\\)"):
        _predict(root, "val", tmp_path / "val.parquet", agents="multi")
    assert not (tmp_path / "val.parquet").exists()


def test_score_on_val_scores_every_scenario(challenge, tmp_path) -> None:
    out = tmp_path / "val.parquet"
    _predict(challenge["focal"], "val", out)
    scores = score_submission(out, challenge["tree"] / "val")
    assert scores["scenarios"] == scores["scenarios_expected"] == scores["tracks"] == 1
    assert scores["scenarios_missing"] == 0
    with pytest.raises(SubmissionError, match=r"2 of the 3 scenarios .* have no prediction"):
        score_submission(out, challenge["tree"])
    missed = score_submission(out, challenge["tree"], allow_missing=True)
    assert missed["scenarios_missing"] == 2 and missed["min_fde_6"] == pytest.approx(scores["min_fde_6"])
    for k in (1, 6):  # each missing scenario is one missed track
        assert missed[f"miss_rate_{k}"] == pytest.approx((scores[f"miss_rate_{k}"] + 2) / 3)
    with pytest.raises(SubmissionError, match="no future to score"):  # the test split has no ground truth
        score_submission(_rename(out, challenge, tmp_path), challenge["tree"] / "test")


def _rename(path: Path, challenge: dict, tmp_path: Path) -> Path:
    """The submission in ``path`` as one for the test scenario's focal track."""
    sid = challenge["plan"]["test"]
    (tid,) = _targets_of(challenge["tree"] / "test" / sid / f"scenario_{sid}.parquet", 3)
    table = pq.read_table(path)
    table = table.set_column(0, "scenario_id", pa.array([sid] * table.num_rows, pa.string()))
    table = table.set_column(1, "track_id", pa.array([tid] * table.num_rows, pa.string()))
    pq.write_table(table, tmp_path / "renamed.parquet")
    return tmp_path / "renamed.parquet"


def test_validate_and_test_refuse_a_split_without_futures(challenge) -> None:
    task = ForecastEvaluation(model=ConstantVelocity(time_layout=AV2_BENCHMARK_LAYOUT))
    dm = TrajectoryDataModule(root=str(challenge["focal"]), batch_size=2, num_workers=0)
    trainer = Trainer(accelerator="cpu", devices=1, logger=False, enable_progress_bar=False, enable_model_summary=False)
    with pytest.raises(ValueError, match="split 'test' .* 1 samples without an observed future.*Run `predict`"):
        trainer.test(task, datamodule=dm, verbose=False)
    assert trainer.validate(task, datamodule=dm, verbose=False)  # val has its futures


def test_training_filters_by_type_and_observed_future(challenge) -> None:
    root = challenge["focal"]
    vehicles = TrajectoryDataModule(root=str(root), batch_size=1, num_workers=0, train_object_types=["vehicle", "bus"])
    with pytest.raises(RuntimeError, match=r"no readable samples that the filter keeps \(.*object_type in \['vehicle'"):
        next(iter(vehicles.make_stream("train", train=True)))  # the one train scenario's focal track is a cyclist
    anyone = TrajectoryDataModule(root=str(root), batch_size=1, num_workers=0)
    assert next(iter(anyone.make_stream("train", train=True))).meta[0]["object_type"] == "cyclist"
    # the test split's target has no future: a training stream over it keeps nothing unless asked to
    with pytest.raises(RuntimeError, match="whole future observed"):
        next(iter(anyone.make_stream("test", train=True)))
    lenient = TrajectoryDataModule(root=str(root), batch_size=1, num_workers=0, train_require_future=False)
    assert not next(iter(lenient.make_stream("test", train=True))).future_valid.any()


# ------------------------------------------------------------------------------ the rule, on one real scene
def _cut(scene, steps: int):
    """``scene`` with only its first ``steps`` steps."""
    from dataclasses import replace

    from scgan_zoo.scene import Tracks

    tr = scene.tracks
    tracks = Tracks(ids=tr.ids, object_types=tr.object_types, sizes=tr.sizes, states=tr.states[:, :steps].copy(),
                    valid=tr.valid[:, :steps].copy(), categories=tr.categories)
    return replace(scene, tracks=tracks, timestamps=scene.timestamps[:steps])


def test_the_benchmark_rule_and_its_errors(av2_sample) -> None:
    from scgan_zoo.data.samples import eligible_targets
    from scgan_zoo.sources.argoverse2 import find_scenarios, load_scenario

    path = find_scenarios(av2_sample)[2]
    scene = load_scenario(path)
    focal = Av2DatasetConfig(targets="focal", **TINY).sample_config()
    scored = Av2DatasetConfig(targets="scored", **TINY).sample_config()
    assert eligible_targets(scene, focal) == [(scene.tracks.ids.index(scene.focal_track_id), 49)]
    want = [scene.tracks.ids.index(t) for t in _targets_of(path, 2)]
    assert sorted(eligible_targets(scene, scored)) == sorted((i, 49) for i in want)
    # a test-split scenario (50 steps) still gives its targets; a shorter one cannot hold t_c
    assert eligible_targets(_cut(scene, 50), scored) == eligible_targets(scene, scored)
    with pytest.raises(ValueError, match=f"scene {scene.scene_id}: 40 steps, so no benchmark step 49"):
        eligible_targets(_cut(scene, 40), focal)
    early = Av2DatasetConfig(targets="focal", current_step=20, **TINY).sample_config()
    with pytest.raises(ValueError, match="history reaches 49 steps back from the benchmark step 20"):
        eligible_targets(scene, early)
    gone = _cut(scene, 110)
    gone.tracks.valid[want[-1], 49] = False
    with pytest.raises(ValueError, match=f"{scene.tracks.ids[want[-1]]}.*not observed at the benchmark step 49"):
        eligible_targets(gone, scored)
    # the old rule is unchanged by the new fields: moving vehicles and buses, never the test split's futureless ones
    moving = Av2DatasetConfig(targets="all", **TINY).sample_config()
    assert moving.eligibility()["rule"] == "moving" and eligible_targets(_cut(scene, 50), moving) == []


def test_manifests_written_before_the_rule_was_recorded_read_as_the_moving_rule() -> None:
    old = {"write_config": {"sample": {"target_types": ["vehicle", "bus"], "min_speed": 1.0, "min_track_category": 3}},
           "splits": {"val": {"samples": 7}}}
    assert split_eligibility(old, "val") == {"rule": "moving", "target_types": ["vehicle", "bus"], "min_speed": 1.0,
                                             "min_track_category": 3}
    assert split_future_observed(old, "val") == {"all": 7, "some": 0, "none": 0}
