#!/usr/bin/env bash
# Regenerates every published table (README.md, MODEL_CARD.md) into docs/results/,
# on the shipped model (and the H36M-PRED model), from the shared data.
#   usage: scripts/results.sh [MODEL.pt [H36M_MODEL.pt]]
set -euo pipefail
cd "$(dirname "$0")/.."
motionmae=${MOTIONMAE:-.venv/bin/motionmae}
model=${1:-motionmae_core/weights/motionmae-small-bandai.pt}
h36m_model=${2:-models/motionmae-small-h36m.pt}  # scripts/train_h36m.sh
cache=$(../shared/data/unpack.sh)
data=$cache/bandai-namco/Bandai-Namco-Research-Motiondataset-2/data
unseen=$cache/bandai-namco/Bandai-Namco-Research-Motiondataset-1/data  # its test split: contents held out of training
out=docs/results
mkdir -p "$out"
"$motionmae" bench --data "$data" --checkpoint "$model" --json "$out/bn2_mib.json" | tee "$out/bn2_mib.txt"
"$motionmae" bench --data "$data" --checkpoint "$model" --protocol keys --json "$out/bn2_keys.json" | tee "$out/bn2_keys.txt"
"$motionmae" bench --data "$data" --checkpoint "$model" --protocol prediction --json "$out/bn2_prediction.json" \
  | tee "$out/bn2_prediction.txt"
"$motionmae" bench --data "$unseen" --checkpoint "$model" --json "$out/bn1_mib.json" | tee "$out/bn1_mib.txt"
"$motionmae" bench --data "$unseen" --checkpoint "$model" --protocol keys --json "$out/bn1_keys.json" | tee "$out/bn1_keys.txt"
# per content (the engine's first guess as a row): where the model's gain is, and where it adds nothing
{ .venv/bin/python scripts/bench_by_content.py --data "$unseen" --model "$model"
  echo
  .venv/bin/python scripts/bench_by_content.py --data "$unseen" --model "$model" --protocol keys; } | tee "$out/bn1_by_content.txt"
# the same on the train contents, one at a time: how well the model fits motion it was trained on
.venv/bin/python scripts/bench_by_content.py --data "$unseen" --model "$model" --seen bow --seen call --seen punch \
  --seen run --seen walk --seen walk-back --seen walk-right | tee "$out/bn1_seen_contents.txt"
.venv/bin/python scripts/bench_by_content.py --data "$data" --model "$model" | tee "$out/bn2_mib_by_content.txt"
# the protocols on BN2's test clips played faster: the model's gain on its first guess shrinks with the pace
{ .venv/bin/python scripts/bench_by_pace.py --data "$data" --model "$model" --windows 300
  echo
  .venv/bin/python scripts/bench_by_pace.py --data "$data" --model "$model" --windows 300 --protocol mib; } \
  | tee "$out/bn2_by_pace.txt"
# the shipped model's add-on on third-party rigs and BN2 rig variants, in Blender (bpy)
.venv/bin/python -m blender_addon.rig_benchmark --json "$out/rigs.json" | tee "$out/rigs.txt"
.venv/bin/python scripts/short_takes_on_another_body.py --data "$cache" | tee "$out/short_takes.txt"
"$motionmae" bench-h36m --data "$cache/h3.6m/dataset" --checkpoint "$h36m_model" --json "$out/h36m_pred.json" | tee "$out/h36m_pred.txt"
# from the table's first line: Blender's BVH importer prints to stdout too
"$motionmae" bench-speed --checkpoint "$model" --blender | sed -n '/^SPEED/,$p' | tee "$out/speed.txt"
