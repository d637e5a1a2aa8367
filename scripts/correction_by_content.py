"""How much the model changes the first guess, and how much that helps, per content of a Bandai-Namco test split.

    .venv/bin/python scripts/correction_by_content.py [--data DIR] [--model M.npz|M.pt] [--k 10] [--every 3]
        [--prototypes]

For each test file (every ``--every``-th), its first 65 frames keyed every k-th frame (and the last), the
engine's first guess and the model's correction of it (``engine.model_correction``, no held-out check):
the median over a content's files of the model's error over the guess's (mean joint distance on the frames
without keys) and of the mean turn the model gives a joint there. Found with it (session 16): the shipped
model turns the joints of standing motions (waves, raised hands) by a fiftieth of a degree, where it
corrects walks and runs by 2 to 6 degrees and cuts their error to about a third. With ``--prototypes`` (a .pt
model) also the mean norm of the last STPR block's temporal-prototype residual and the mean deviation of that
block's LayerNorm input per token (session 18, keys every 10 frames: 60-63 and 10.2-10.6 on standing motions,
4.5-4.7 and 2.1-2.4 on walks and runs: one vector swamps every token of a standing window, the switch that
leaves its first guess as it is).
"""

from __future__ import annotations

import argparse
import collections
from pathlib import Path

import numpy as np

from motionmae_core import runtime
from motionmae_core.app.cli import load_fill_model
from motionmae_core.data import windows
from motionmae_core.motion import baselines, bvh, engine, rotations
from motionmae_core.motion.skeleton import forward_kinematics_quaternion

WINDOW = 65
BANDAI_2 = Path("/tmp/motionmae-data/bandai-namco/Bandai-Namco-Research-Motiondataset-2/data")


def last_prototype_sizes(model, roots, quaternions, known) -> tuple[float, float]:
    """The mean norm of the last STPR block's temporal-prototype MLP output, and the mean deviation per token of
    that block's LayerNorm input, on one window prepared as in training (the first guess, its canonical frame)."""
    import torch

    from motionmae_core.model.motionmae import PrototypeResidualBlock

    block = [b for b in model.blocks if isinstance(b, PrototypeResidualBlock)][-1]
    seen = {}
    hooks = [
        block.temporal_mlp.register_forward_hook(lambda module, inputs, output: seen.update(prototype=output)),
        block.norm.register_forward_hook(lambda module, inputs, output: seen.update(tokens=inputs[0])),
    ]
    try:
        with torch.no_grad():
            as_batch = [torch.as_tensor(np.asarray(value)[None], dtype=torch.float32) for value in (roots, quaternions)]
            model.reconstruct(*as_batch, torch.as_tensor(known[None]))
    finally:
        for hook in hooks:
            hook.remove()
    return float(seen["prototype"].norm(dim=-1).mean()), float(seen["tokens"].std(dim=-1, unbiased=False).mean())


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
    parser.add_argument("--prototypes", action="store_true", help="Also the last STPR block's sizes (a .pt model).")
    args = parser.parse_args()
    if args.prototypes and not args.model.endswith(".pt"):
        parser.error("--prototypes needs a torch checkpoint (.pt)")
    model = load_fill_model(Path(args.model))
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
        content = windows.content_of(path.name, dataset)
        sizes = last_prototype_sizes(model, roots, quaternions, known) if args.prototypes else ()
        results[content].append((model_error / guess_error, degrees, *sizes))
    print(f"{args.model} on {args.data} (test split, one file in {args.every}), keys every {args.k} frames")
    sizes = f"{'prototype norm':>16}{'token deviation':>17}" if args.prototypes else ""
    print(f"{'content':<24}{'files':>6}{'model / guess error':>22}{'mean turn, degrees':>20}{sizes}")
    for content, values in sorted(results.items()):
        ratio, degrees, *sizes = np.median(np.array(values), axis=0)
        columns = "".join(f"{size:>16.1f}" if index == 0 else f"{size:>17.2f}" for index, size in enumerate(sizes))
        print(f"{content:<24}{len(values):>6}{ratio:>22.2f}{degrees:>20.3f}{columns}")


if __name__ == "__main__":
    main()
