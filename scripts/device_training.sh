#!/usr/bin/env bash
# The training run for a session lent a GPU (issue 21 needs a model that generalises), prepared so that the
# lent machine (15 minutes of device time in all, its start included) only trains: packing the data before
# and averaging, exporting and scoring after all happen on this machine.
#
#   scripts/device_training.sh pack BN2_DIR BN1_DIR [H36M_DIR]
#                                                     here: the train splits as clip packs in packs/
#                                                     (about 50 MB, 83 MB with Human3.6M's train
#                                                     subjects carried onto Bandai-Namco's skeleton;
#                                                     listed in .git/info/exclude)
#   scripts/device_training.sh train "$OUT"           on the device (the run tool's command, with
#                                                     carry ["packs"]): TRAIN_MINUTES (default 7) of
#                                                     fine-tuning of session 11's Bandai-Namco-2 model on
#                                                     every packed train split, with the augmentations, to
#                                                     $OUT/bandai/finetune.pt
#   scripts/device_training.sh finish FILES_AT DIR    here: that fine-tuning averaged with session 11's model
#                                                     as the shipped weights were (0.7 of the fine-tuning,
#                                                     SHARE), exported, in DIR; then the commands that
#                                                     decide whether it ships
set -euo pipefail
motionmae=${MOTIONMAE:-.venv/bin/motionmae}
base_model=models/motionmae-small-bn2.pt
usage="usage: scripts/device_training.sh pack BN2_DIR BN1_DIR [H36M_DIR] | train OUT_DIR | finish FILES_AT DIR"
case "${1:-}" in
pack)
  mkdir -p packs
  "$motionmae" pack "${2:?$usage}" packs/bn2_train.npz
  "$motionmae" pack "${3:?$usage}" packs/bn1_train.npz
  if [ -n "${4:-}" ]; then
    "$motionmae" pack "$4" packs/h36m_onto_bn2_train.npz --onto packs/bn2_train.npz
  fi
  grep -qxF "packs/" .git/info/exclude 2>/dev/null || echo "packs/" >> .git/info/exclude
  ls -l packs
  ;;
train)
  out=${2:?$usage}
  # the device has python and torch but not this project's virtual environment: say what it lacks at once
  # (where click or tqdm is missing, carry their wheels too and pip install --no-index them first)
  python -c "import torch, click, tqdm, numpy; print('torch', torch.__version__, 'cuda', torch.cuda.is_available())"
  data=(--data packs/bn2_train.npz --data packs/bn1_train.npz)  # Bandai-Namco-2 first: its skeleton is the model's
  if [ -f packs/h36m_onto_bn2_train.npz ]; then data+=(--data packs/h36m_onto_bn2_train.npz); fi
  python -m motionmae_core.training finetune "${data[@]}" \
    --init "$base_model" --out "$out/bandai" --minutes "${TRAIN_MINUTES:-7}" --lr "${LR:-3e-4}" \
    --batch-size "${BATCH_SIZE:-64}" --seed "${SEED:-19}" --checkpoint-every "${CHECKPOINT_EVERY:-500}"
  ;;
finish)
  files_at=${2:?$usage}
  dir=${3:?$usage}
  mkdir -p "$dir"
  "$motionmae" train average "$base_model" "$files_at/bandai/finetune.pt" --share "${SHARE:-0.7}" \
    --out "$dir/motionmae-small-bandai.pt"
  "$motionmae" export "$dir/motionmae-small-bandai.pt" "$dir/motionmae-small-bandai.npz"
  cat <<EOF
Wrote $dir/motionmae-small-bandai.pt and .npz. It ships only if BN2-MIB and BN2-KEYS are within 5 % of the
shipped model's (docs/results/bn2_*.txt); score it with, for BN1_DIR, BN2_DIR (../shared/data/unpack.sh):
  $motionmae bench --data BN2_DIR --checkpoint $dir/motionmae-small-bandai.pt [--protocol keys]
  $motionmae bench --data BN1_DIR --checkpoint $dir/motionmae-small-bandai.pt [--protocol keys]
  .venv/bin/python scripts/bench_by_content.py --data BN1_DIR --model $dir/motionmae-small-bandai.pt
whether it adds anything to its first guess on third-party motion:
  .venv/bin/python scripts/rigs_with_the_whole_model.py --eased --model $dir/motionmae-small-bandai.npz -- --method model
and, with its two files copied over motionmae_core/weights/ (the add-on's shipped model), the rig benchmark:
  .venv/bin/python -m blender_addon.rig_benchmark
EOF
  ;;
*)
  echo "$usage" >&2
  exit 2
  ;;
esac
