"""How much the model changes the first guess, and how much that helps, per content of a Bandai-Namco test split.

    .venv/bin/python scripts/correction_by_content.py [--data DIR] [--model M.npz|M.pt] [--k 10] [--every 3]

For each test file (every ``--every``-th), its first 65 frames keyed every k-th frame (and the last), the
engine's first guess and the model's correction of it (``engine.model_correction``, no held-out check):
the median over a content's files of the model's error over the guess's (mean joint distance on the frames
without keys) and of the mean turn the model gives a joint there. Found with it (session 16): the shipped
model turns the joints of standing motions (waves, raised hands) by a fiftieth of a degree, where it
corrects walks and runs by 2 to 6 degrees and cuts their error to about a third.
"""

from __future__ import annotations

import argparse
import collections
import re
from pathlib import Path

import numpy as np

from motionmae_core import runtime
from motionmae_core.data import windows
from motionmae_core.motion import baselines, bvh, engine, rotations
from motionmae_core.motion.skeleton import forward_kinematics_quaternion

WINDOW = 65
BANDAI_2 = Path("/tmp/motionmae-data/bandai-namco/Bandai-Namco-Research-Motiondataset-2/data")


def load(path: str):
    if path.endswith(".pt"):
        from motionmae_core.model import checkpoint  # torch only for a checkpoint

        return checkpoint.load_model(path).eval()
    return runtime.load_model(path)


def joint_error(root_positions, local_quaternions, true_roots, true_quaternions, skeleton, frames) -> float:
    """The mean joint distance from the truth over ``frames``."""
    positions = forward_kinematics_quaternion(local_quaternions, root_positions, skeleton)[1]
    truth = forward_kinematics_quaternion(true_quaternions, true_roots, skeleton)[1]
    return float(np.linalg.norm(positions - truth, axis=-1).mean(axis=-1)[frames].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=str(BANDAI_2))
    parser.add_argument("--model", default=str(runtime.shipped_model_path()))
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--every", type=int, default=3)
    args = parser.parse_args()
    model = load(args.model)
    dataset = windows.dataset_of(args.data)
    files = sorted(p for p in Path(args.data).glob("*.bvh") if windows.split_of(p.name, dataset) == "test")
    results = collections.defaultdict(list)
    for path in files[:: args.every]:
        motion = bvh.read_bvh(path)
        if len(motion.root_positions) < WINDOW:
            continue
        roots, quaternions = motion.root_positions[:WINDOW], motion.local_quaternions[:WINDOW]
        known = np.zeros((WINDOW, motion.skeleton.num_joints), dtype=bool)
        known[:: args.k] = known[-1] = True
        step, turn = engine.model_correction(model, roots, quaternions, known, 1.0)
        guess_roots, guess_quaternions = baselines.first_guess(roots, quaternions, known)
        corrected = guess_roots + step, rotations.quaternion_multiply(guess_quaternions, turn)
        unknown = ~known.all(axis=1)
        truth = roots, quaternions
        model_error = joint_error(*corrected, *truth, motion.skeleton, unknown)
        guess_error = joint_error(guess_roots, guess_quaternions, *truth, motion.skeleton, unknown)
        degrees = np.degrees(np.linalg.norm(rotations.quaternion_to_axis_angle(turn), axis=-1))[unknown].mean()
        content = re.match(r"dataset-\d_([^_]+)_", path.name).group(1)
        results[content].append((model_error / guess_error, degrees))
    print(f"{args.model} on {args.data} (test split, one file in {args.every}), keys every {args.k} frames")
    print(f"{'content':<24}{'files':>6}{'model / guess error':>22}{'mean turn, degrees':>20}")
    for content, values in sorted(results.items()):
        ratio, degrees = np.median(np.array(values), axis=0)
        print(f"{content:<24}{len(values):>6}{ratio:>22.2f}{degrees:>20.3f}")


if __name__ == "__main__":
    main()
