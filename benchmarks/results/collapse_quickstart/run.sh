#!/bin/bash
# The collapse-diagnostics runs of benchmarks/README.md: GAN-only SC-GAN at the Quickstart config, one thread,
# 24 minutes, validation every 150 batches on 6 val batches; resumes from RUN/ckpt/last.ckpt when restarted.
# usage: run.sh NAME [extra fit options...]   (env: DATA, the dataset root; OUT, where runs go)
set -euo pipefail
name=$1; shift
repo=$(cd "$(dirname "$0")/../../.." && pwd)
run=$(realpath -m "${OUT:-$repo/runs/collapse}/$name")
data=${DATA:-$repo/data/quickstart}
mkdir -p "$run"
resume=()
[ -f "$run/ckpt/last.ckpt" ] && resume=(--ckpt_path "$run/ckpt/last.ckpt")
cd "$repo"
OMP_NUM_THREADS=1 exec nice -n 10 python -m scgan_zoo fit --config configs/quickstart.yaml \
  --model.init_args.variety_loss_weight 0 \
  --data.root "$data" --data.num_workers 0 --trainer.accelerator cpu --trainer.max_steps 2000 \
  --trainer.max_time 00:00:24:00 --trainer.default_root_dir "$run" --trainer.logger.init_args.save_dir "$run" \
  --trainer.callbacks "[{\"class_path\": \"lightning.pytorch.callbacks.ModelCheckpoint\", \"init_args\": {\"dirpath\": \"$run/ckpt\", \"save_last\": true, \"save_top_k\": 1, \"every_n_train_steps\": 50}}]" \
  --trainer.enable_progress_bar false --trainer.val_check_interval 150 \
  --trainer.check_val_every_n_epoch null --trainer.limit_val_batches 6 --trainer.log_every_n_steps 10 \
  "$@" "${resume[@]}" > "$run/log.txt" 2>&1
