#!/usr/bin/env bash
# Trains MotionMAE for H36M-PRED (issue 6) on Human3.6M's train subjects: pre-training under random
# masks, then fine-tuning with the first 10 frames known and the 25 after them hidden, on 35-frame
# windows at 25 Hz with the "K" decoder (no phase module). Writes models/motionmae-small-h36m.pt.
#   usage: scripts/train_h36m.sh H36M_DIR OUT_DIR      (H36M_DIR: the h3.6m/dataset folder)
set -euo pipefail
data=${1:?usage: scripts/train_h36m.sh H36M_DIR OUT_DIR}
out=${2:?usage: scripts/train_h36m.sh H36M_DIR OUT_DIR}
motionmae=${MOTIONMAE:-.venv/bin/motionmae}
threads=${THREADS:-2}
resume=$([ -f "$out/pretrain.pt" ] && echo --resume || true)
"$motionmae" train pretrain --data "$data" --dataset h36m --out "$out" --size small --decoder K --window 35 \
  --minutes "${PRETRAIN_MINUTES:-10}" --threads "$threads" --seed 0 $resume
resume=$([ -f "$out/finetune.pt" ] && echo --resume || true)
"$motionmae" train finetune --data "$data" --dataset h36m --out "$out" --init "$out/pretrain.pt" --masks prediction \
  --minutes "${FINETUNE_MINUTES:-25}" --threads "$threads" --seed 0 $resume
mkdir -p models
"${PYTHON:-.venv/bin/python}" -c "import sys; from motionmae_core.model.checkpoint import save_without_optimizer; \
save_without_optimizer(sys.argv[1], sys.argv[2])" "$out/finetune.pt" "${MODEL:-models/motionmae-small-h36m.pt}"
