"""Short takes on a body not the model's, filled against the take's own Bezier curves (numpy, no Blender).

A held-out check of the engine's rule that a fill is never worse than the keys' curves, on takes the rig
benchmark does not hold: excerpts of 50, 70 and 90 frames from Bandai-Namco-1's test contents (byebye, kick,
walk-left: not trained on) and Bandai-Namco-2's `_005` takes, their bones 1.2x as long as the model's (another
body: no prior trust in the model, the held-out keys alone decide), keyed every k frames. Prints, per dataset and
k, the fill's mean joint error on the non-key frames over the curves' (median, mean, largest, takes above 1).

    python scripts/short_takes_on_another_body.py [--data CACHE] [--k 10,20]
"""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

import numpy as np

from motionmae_core.app.cli import load_fill_model
from motionmae_core.evaluation.provenance import provenance_line
from motionmae_core.motion import bvh, engine
from motionmae_core.motion.skeleton import Motion, Skeleton

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "motionmae_core" / "weights" / "motionmae-small-bandai.npz"
BN1_TEST_CONTENTS = ("byebye", "kick", "walk-left")
EXCERPT_FRAMES = (50, 70, 90)
BONE_SCALE = 1.2


def takes(data: Path):
    """(dataset, file) for the Bandai-Namco-1 test contents and the Bandai-Namco-2 `_005` takes."""
    root = data / "bandai-namco"
    bn1 = sorted(glob.glob(str(root / "Bandai-Namco-Research-Motiondataset-1" / "data" / "*.bvh")))
    bn2 = sorted(glob.glob(str(root / "Bandai-Namco-Research-Motiondataset-2" / "data" / "*_005.bvh")))
    yield from (("BN1", f) for f in bn1 if any(f"_{content}_" in f for content in BN1_TEST_CONTENTS))
    yield from (("BN2", f) for f in bn2)


def excerpts(path: str):
    """The take's excerpts from its start and its middle, on a body with bones BONE_SCALE times as long."""
    take = bvh.read_bvh(path)
    skeleton = take.skeleton
    offsets = np.concatenate([skeleton.offsets[:1], BONE_SCALE * skeleton.offsets[1:]])
    body = Skeleton(skeleton.names, skeleton.parents, offsets)
    for length in EXCERPT_FRAMES:
        for start in (0, take.num_frames // 2):
            if start + length <= take.num_frames:
                frames = slice(start, start + length)
                yield Motion(body, take.root_positions[frames], take.local_quaternions[frames], take.frame_time)


def joint_error(true_positions: np.ndarray, filled: Motion, known: np.ndarray) -> float:
    """Mean joint distance from the true positions (T, J, 3) on the frames without a key."""
    return float(np.linalg.norm(filled.global_positions() - true_positions, axis=-1)[~known[:, 0]].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("/tmp/motionmae-data"), help="the unpacked data")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="an exported model (.npz)")
    parser.add_argument("--k", default="10,20", help="key every k-th frame; comma-separated")
    args = parser.parse_args()
    model = load_fill_model(args.model)
    ratios: dict[tuple[str, int], list[float]] = {}
    for dataset, path in takes(args.data):
        for take in excerpts(path):
            true_positions = take.global_positions()
            for k in (int(k) for k in args.k.split(",")):
                known = np.zeros(take.local_quaternions.shape[:2], dtype=bool)
                known[::k] = known[-1] = True
                curves = engine.BezierCurves(take, known)
                filled = engine.fill_motion(take, known, model, curves)
                ratio = joint_error(true_positions, filled, known) / joint_error(true_positions, curves.motion, known)
                ratios.setdefault((dataset, k), []).append(ratio)
    print(f"short takes on another body (bones {BONE_SCALE}x): fill / the take's Bezier curves; {args.model.name}")
    print(provenance_line())
    print(f"{'data':5} {'k':>3} {'takes':>6} {'median':>8} {'mean':>8} {'largest':>8} {'above 1':>8}")
    for (dataset, k), values in sorted(ratios.items()):
        values = np.array(values)
        above = int((values > 1.0 + 1e-9).sum())
        print(
            f"{dataset:5} {k:>3} {len(values):>6} {np.median(values):>8.4f} {values.mean():>8.4f} "
            f"{values.max():>8.4f} {above:>8}"
        )


if __name__ == "__main__":
    main()
