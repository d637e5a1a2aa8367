"""A published protocol (BN2-MIB / BN2-KEYS, docs/benchmark.md) on test clips played faster than they were captured.

    .venv/bin/python scripts/bench_by_pace.py --data BN2_DIR [--protocol mib|keys] [--pace 1 --pace 2 ...]
        [--windows N] [--model M.npz|M.pt ...]

Bandai-Namco's actors walk, run and wave at their own pace; an animator's take (a dance, a fight, a game
cycle) is often faster. Each ``--pace`` plays every test clip that many times as fast at the same frame rate
(:func:`motionmae_core.data.windows.played_faster`) before it is cut into the protocol's windows; the L2P
statistics are the train split's at its own pace, as the published tables' are. ``--windows N`` scores N
windows drawn (seed 0) from each pace's instead of all. Prints L2P per pace for interpolation, the engine's first
guess (the cubic the model corrects) and each model through the engine, each over interpolation's. Found with
it (session 31, docs/results/bn2_by_pace.txt): the shipped model's gain on its first guess shrinks as the
motion speeds up.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from motionmae_core import runtime
from motionmae_core.app.cli import load_fill_model
from motionmae_core.data import windows
from motionmae_core.evaluation import benchmark
from motionmae_core.evaluation.provenance import provenance_line

FIRST_GUESS = "first_guess"


def drawn(test: windows.MotionWindows, count: int | None) -> windows.MotionWindows:
    if count is None or count >= len(test):
        return test
    index = np.sort(np.random.default_rng(0).choice(len(test), size=count, replace=False))
    return windows.MotionWindows(
        test.skeleton,
        test.root_positions[index],
        test.local_quaternions[index],
        test.files,
        test.file_index[index],
        test.start_frame[index],
        test.frame_time,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="A Bandai-Namco-1 or -2 folder of BVH files.")
    parser.add_argument("--protocol", choices=("mib", "keys"), default="keys")
    parser.add_argument("--pace", action="append", type=float, help="Times the capture's speed (default 1, 1.5, 2).")
    parser.add_argument("--windows", type=int, default=None, help="Windows scored per pace (default: all).")
    parser.add_argument(
        "--model",
        action="append",
        metavar="FILE",
        help="Weights (.npz) or a checkpoint (.pt); default: the shipped one.",
    )
    args = parser.parse_args()
    paces = args.pace or [1.0, 1.5, 2.0]
    if min(paces) <= 0:
        parser.error("--pace must be positive")
    dataset = windows.dataset_of(args.data)
    models = {Path(path).stem: load_fill_model(Path(path)) for path in args.model or [runtime.shipped_model_path()]}
    methods = benchmark.baseline_methods()
    methods[FIRST_GUESS] = benchmark.first_guess_method()
    methods.update({name: benchmark.engine_method(model) for name, model in models.items()})
    statistics = windows.l2p_statistics(args.data, dataset, progress=False)
    drawn_note = "all windows" if args.windows is None else f"{args.windows} windows per pace drawn with seed 0"
    print(f"{args.data} ({dataset}), {args.protocol} protocol on the test split played faster, {drawn_note};")
    print("L2P (method / interpolation), statistics of the train split at its own pace")
    print(provenance_line())
    for pace in paces:
        test = windows.load_windows(
            args.data,
            "test",
            benchmark.EVALUATION_WINDOW,
            benchmark.EVALUATION_OFFSET,
            dataset,
            progress=False,
            speed=pace,
        )
        test = drawn(test, args.windows)
        tasks = benchmark.PROTOCOLS[args.protocol]()
        scores = benchmark.evaluate(test, statistics, methods, tasks, progress=False)
        print(f"\npace {pace:g}x: {len(test)} windows")
        print(
            benchmark.format_l2p_over_reference(
                scores, [name for name in methods if name != "zero_velocity"], args.protocol
            )
        )


if __name__ == "__main__":
    main()
