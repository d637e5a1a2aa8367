#!/usr/bin/env bash
# Trains the shipped `small` MotionMAE within wall-clock budgets (MODEL_CARD.md says what each stage
# got when the shipped weights were made), then exports the torch-free weights:
#  1. pae, pretrain and finetune on the Bandai-Namco-2 train split (session 8; the weights shipped until
#     session 14 then had 80 and then 118 more minutes of fine-tuning, `train finetune --init ... --minutes 80
#     --lr 5e-4 --seed 1` and `--minutes 118 --lr 5e-4 --seed 3`);
#  2. that model fine-tuned on Bandai-Namco-2 and Bandai-Namco-1's train splits together (with the
#     augmentations: mirroring, slowing down, in-place variants);
#  3. the weight-space average of the two, 0.3 / 0.7: most of what 2 gains on unseen motion, little of
#     what it loses on Bandai-Namco-2.
#   usage: scripts/train_small.sh BN2_DATA_DIR BN1_DATA_DIR OUT_DIR
set -euo pipefail
data=${1:?usage: scripts/train_small.sh BN2_DATA_DIR BN1_DATA_DIR OUT_DIR}
more_data=${2:?usage: scripts/train_small.sh BN2_DATA_DIR BN1_DATA_DIR OUT_DIR}
out=${3:?usage: scripts/train_small.sh BN2_DATA_DIR BN1_DATA_DIR OUT_DIR}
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
resume=$([ -f "$out/bandai/finetune.pt" ] && echo --resume || true)
"$motionmae" train finetune --data "$data" --data "$more_data" --out "$out/bandai" --init "$out/finetune.pt" \
  --minutes "${GENERALISE_MINUTES:-140}" --lr 3e-4 --threads "$threads" --seed 7 $resume
# what ships: the average (without optimizer state) and the torch-free export of it
weights=${WEIGHTS_DIR:-motionmae_core/weights}
mkdir -p "$weights"
"$motionmae" train average "$out/finetune.pt" "$out/bandai/finetune.pt" --share 0.7 --out "$weights/motionmae-small-bandai.pt"
"$motionmae" export "$weights/motionmae-small-bandai.pt" "$weights/motionmae-small-bandai.npz"
