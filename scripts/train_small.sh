#!/usr/bin/env bash
# Trains the shipped `small` MotionMAE on the Bandai-Namco-2 train split, all three stages,
# within a wall-clock budget (session 8's numbers in MODEL_CARD.md; the shipped weights then had
# 80 and then 118 more minutes of fine-tuning, `train finetune --init ... --minutes 80 --lr 5e-4 --seed 1`
# and `--minutes 118 --lr 5e-4 --seed 3`), then
# exports the torch-free weights.   usage: scripts/train_small.sh DATA_DIR OUT_DIR
set -euo pipefail
data=${1:?usage: scripts/train_small.sh DATA_DIR OUT_DIR}
out=${2:?usage: scripts/train_small.sh DATA_DIR OUT_DIR}
motionmae=${MOTIONMAE:-.venv/bin/motionmae}
threads=${THREADS:-2}
resume=$([ -f "$out/pae.pt" ] && echo --resume || true)
"$motionmae" train pae --data "$data" --out "$out" --size small --minutes "${PAE_MINUTES:-3}" --threads "$threads" --seed 0 $resume
resume=$([ -f "$out/pretrain.pt" ] && echo --resume || true)
"$motionmae" train pretrain --data "$data" --out "$out" --size small --phase "$out/pae.pt" \
  --minutes "${PRETRAIN_MINUTES:-20}" --threads "$threads" --seed 0 $resume
resume=$([ -f "$out/finetune.pt" ] && echo --resume || true)
"$motionmae" train finetune --data "$data" --out "$out" --init "$out/pretrain.pt" \
  --minutes "${FINETUNE_MINUTES:-65}" --threads "$threads" --seed 0 $resume
# what ships: the checkpoint without its optimizer state, and the torch-free export of it
weights=${WEIGHTS_DIR:-motionmae_core/weights}
mkdir -p "$weights"
"${PYTHON:-.venv/bin/python}" -c "import sys; from motionmae_core.model.checkpoint import save_without_optimizer; \
save_without_optimizer(sys.argv[1], sys.argv[2])" "$out/finetune.pt" "$weights/motionmae-small-bn2.pt"
"$motionmae" export "$weights/motionmae-small-bn2.pt" "$weights/motionmae-small-bn2.npz"
