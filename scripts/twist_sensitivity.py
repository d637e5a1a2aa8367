"""How much the model's fill changes when the same motion comes in other twist conventions.

    .venv/bin/python scripts/twist_sensitivity.py [--data DIR] [--model M.npz|M.pt] [--degrees 5,12,20]
        [--k 10] [--every 4]

For each moving test file of Bandai-Namco-2 (every ``--every``-th; walks, turns and runs: on standing motion
the model leaves its first guess as it is), its first 65 frames keyed every k-th frame (and the last), filled
by the engine's first guess and the model's correction of it (``engine.model_correction``, no held-out check),
once as the file has it and once with the upper arms and thighs turned about their own axes by ``--degrees``
and the forearms and shins turned back (:func:`.augmentation.retwisted`): every joint where it was, the motion
the same, as another rig's conventions or an IK solver would twist the limbs (a Rigify leg in IK holds the
Bandai-Namco walk with its thighs twisted by 12 degrees). Prints the mean joint error (cm, frames without
keys) of both fills per content; the first guess, which interpolates each joint on its own, is the same
either way.
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np
import torch

from motionmae_core import runtime
from motionmae_core.app.cli import load_fill_model
from motionmae_core.data import augmentation, windows
from motionmae_core.motion import baselines, bvh, engine, rotations
from motionmae_core.motion.skeleton import forward_kinematics_quaternion

WINDOW = 65
BANDAI_2 = Path("/tmp/motionmae-data/bandai-namco/Bandai-Namco-Research-Motiondataset-2/data")
TWISTED = ("UpperArm_L", "UpperArm_R", "UpperLeg_L", "UpperLeg_R")


def twisted_limbs(skeleton, local_quaternions: np.ndarray, degrees: float) -> np.ndarray:
    axes = augmentation.twist_axes(skeleton)
    angles = np.zeros((1, skeleton.num_joints))
    angles[0, [skeleton.names.index(name) for name in TWISTED]] = np.radians(degrees)
    turned = augmentation.retwisted(
        torch.as_tensor(local_quaternions[None]), skeleton.parents, torch.as_tensor(axes), torch.as_tensor(angles)
    )
    return turned[0].numpy()


def fill_error(model, roots, quaternions, known, skeleton) -> float:
    step, turn = engine.model_correction(model, roots, quaternions, known, 1.0)
    guess_roots, guess_quaternions = baselines.first_guess(roots, quaternions, known)
    filled = forward_kinematics_quaternion(
        rotations.quaternion_multiply(guess_quaternions, turn), guess_roots + step, skeleton
    )
    truth = forward_kinematics_quaternion(quaternions, roots, skeleton)
    unknown = ~known.all(axis=1)
    return float(np.linalg.norm(filled[1] - truth[1], axis=-1).mean(axis=-1)[unknown].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=str(BANDAI_2))
    parser.add_argument("--model", default=str(runtime.shipped_model_path()))
    parser.add_argument("--degrees", default="5,12,20")
    parser.add_argument("--k", type=int, default=10)
    parser.add_argument("--every", type=int, default=4)
    args = parser.parse_args()
    model = load_fill_model(Path(args.model))
    all_degrees = [float(value) for value in args.degrees.split(",")]
    dataset = windows.dataset_of(args.data)
    files = sorted(p for p in Path(args.data).glob("*.bvh") if windows.split_of(p.name, dataset) == "test")
    errors = collections.defaultdict(list)
    for path in files[:: args.every]:
        content = windows.content_of(path.name, dataset)
        if "wave" in content or "raise" in content:
            continue
        motion = bvh.read_bvh(path)
        if motion.num_frames < WINDOW:
            continue
        roots, quaternions = motion.root_positions[:WINDOW], motion.local_quaternions[:WINDOW]
        known = np.zeros((WINDOW, motion.skeleton.num_joints), dtype=bool)
        known[:: args.k] = known[-1] = True
        row = [fill_error(model, roots, quaternions, known, motion.skeleton)]
        for degrees in all_degrees:
            row.append(
                fill_error(model, roots, twisted_limbs(motion.skeleton, quaternions, degrees), known, motion.skeleton)
            )
        errors[content].append(row)
    print(f"{args.model} on {args.data} (test split, moving contents, one file in {args.every}), k = {args.k}")
    print("mean joint error (cm) of the model's fill, the upper arms and thighs twisted by:")
    header = "".join(f"{f'{degrees:g} deg':>10}" for degrees in all_degrees)
    print(f"{'content':<18}{'files':>6}{'0 deg':>10}{header}")
    for content, rows in sorted(errors.items()):
        mean = np.mean(rows, axis=0)
        print(f"{content:<18}{len(rows):>6}" + "".join(f"{value:>10.2f}" for value in mean))
    mean = np.mean([row for rows in errors.values() for row in rows], axis=0)
    print(f"{'all':<18}{sum(map(len, errors.values())):>6}" + "".join(f"{value:>10.2f}" for value in mean))


if __name__ == "__main__":
    main()
