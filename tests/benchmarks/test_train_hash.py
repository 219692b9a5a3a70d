"""benchmarks/train_hash.py: the state-dict hash sees every name, dtype, shape and byte, and nothing else."""

from __future__ import annotations

import hashlib

import torch

from benchmarks.train_hash import fit_args, state_dict_sha256


def test_state_dict_hash_sees_names_dtypes_shapes_and_bytes() -> None:
    a = {"w": torch.arange(6.0).view(2, 3), "n": torch.tensor(3)}
    base = state_dict_sha256(a)
    assert state_dict_sha256(dict(reversed(list(a.items())))) == base  # insertion order does not count
    assert state_dict_sha256({**a, "w": a["w"].t().contiguous().t()}) == base  # memory layout does not count
    bumped = a["w"].clone()
    bumped.view(-1).view(torch.int32)[4] += 1  # one ulp of one value
    assert state_dict_sha256({**a, "w": bumped}) != base
    assert state_dict_sha256({**a, "w": a["w"].view(3, 2)}) != base
    assert state_dict_sha256({**a, "w": a["w"].double()}) != base
    assert state_dict_sha256({"v": a["w"], "n": a["n"]}) != base
    # by hand for one tensor: name|dtype|shape| then the bytes
    t = torch.tensor([1.0, 2.0])
    want = hashlib.sha256(b"x|torch.float32|(2,)|" + t.numpy().tobytes()).hexdigest()
    assert state_dict_sha256({"x": t}) == want


def test_fit_args_are_the_quickstart_run_with_the_extra_options_last(tmp_path) -> None:
    args = fit_args(tmp_path / "q.yaml", tmp_path / "d", tmp_path / "o", 4, 6, ["--model.init_args.n_critic", "2"])
    assert args[:3] == ["fit", "--config", str(tmp_path / "q.yaml")]
    pairs = dict(zip(args[3:-2:2], args[4:-2:2], strict=True))
    assert pairs["--trainer.max_steps"] == "4" and pairs["--trainer.limit_val_batches"] == "0"
    assert pairs["--data.num_workers"] == "0" and pairs["--data.synthetic.scenes"] == "6"
    assert args[-2:] == ["--model.init_args.n_critic", "2"]  # last: it overrides what came before
