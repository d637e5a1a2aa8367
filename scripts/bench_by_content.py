"""A published protocol (BN2-MIB / BN2-KEYS, docs/benchmark.md) scored on each content of a Bandai-Namco test split.

    .venv/bin/python scripts/bench_by_content.py --data BN1_DIR [--protocol mib|keys] [--model M.npz|M.pt ...]

The aggregate hides where a model generalises: each test content is scored apart, through ``motionmae bench``'s own
``run_benchmark`` on a folder that links every train file (the L2P statistics are the whole split's) and that
content's test files. Prints L2P per content for interpolation, the engine's first guess (the cubic through the
keys that the model corrects: what the engine gives where it turns the model down and no curves are given) and
each model through the engine, each over interpolation's. Found with it (session 18, docs/results/bn1_by_content.txt):
on Bandai-Namco-1's test contents, which no training file holds, the shipped model is far better than
interpolation and its own first guess on walk-left (whose mirror image, walk-right, it was trained on) and worse
than both on byebye and kick. With ``--seen CONTENT`` (Bandai-Namco-1) the named train contents are scored
instead, one at a time (the L2P statistics then from every other file): how well the model fits motion it was
trained on, beside how it does on contents it was not (docs/results/bn1_seen_contents.txt).
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path

from motionmae_core import runtime
from motionmae_core.app.cli import load_fill_model
from motionmae_core.data import windows
from motionmae_core.evaluation import benchmark
from motionmae_core.evaluation.provenance import provenance_line

FIRST_GUESS = "first_guess"


def files_by_test_content(data_dir: Path, dataset: str) -> tuple[list[Path], dict[str, list[Path]]]:
    train, test = [], collections.defaultdict(list)
    for path in sorted(data_dir.glob("*.bvh")):
        if windows.split_of(path.name, dataset) == "train":
            train.append(path)
        else:
            test[windows.content_of(path.name, dataset)].append(path)
    return train, dict(test)


def scored_contents(data_dir: Path, dataset: str, seen: list[str] | None):
    """(content, the files its L2P statistics come from, its files): each test content against the train split,
    or each ``seen`` train content against every other file (the test split moved onto that content alone)."""
    if not seen:
        train, test = files_by_test_content(data_dir, dataset)
        yield from ((content, train, files) for content, files in test.items())
        return
    test_contents = windows.BANDAI_1_TEST_CONTENTS
    try:
        for content in seen:
            windows.BANDAI_1_TEST_CONTENTS = (content,)  # the split that every loader reads while it is scored
            others, files = files_by_test_content(data_dir, dataset)
            if content not in files:
                raise SystemExit(f"{data_dir}: no file of content {content!r}")
            yield content, others, files[content]
    finally:
        windows.BANDAI_1_TEST_CONTENTS = test_contents


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", required=True, type=Path, help="A Bandai-Namco-1 or -2 folder of BVH files.")
    parser.add_argument("--protocol", choices=("mib", "keys"), default="mib")
    parser.add_argument(
        "--model",
        action="append",
        metavar="FILE",
        help="Weights (.npz) or a checkpoint (.pt); default: the shipped one.",
    )
    parser.add_argument(
        "--seen",
        action="append",
        metavar="CONTENT",
        help="Bandai-Namco-1 only: score this train content instead of the test split (repeatable).",
    )
    args = parser.parse_args()
    dataset = windows.dataset_of(args.data)
    if args.seen and dataset != "bandai1":
        parser.error("--seen names Bandai-Namco-1 contents")
    models = {Path(path).stem: load_fill_model(Path(path)) for path in args.model or [runtime.shipped_model_path()]}
    methods = {FIRST_GUESS: benchmark.first_guess_method()}
    methods.update({name: benchmark.engine_method(model) for name, model in models.items()})
    scored = "train content, each scored as the test split" if args.seen else "test content"
    print(f"{args.data} ({dataset}), {args.protocol} protocol, L2P per {scored} (method / interpolation)")
    print(provenance_line())
    for content, train, files in scored_contents(args.data, dataset, args.seen):
        with tempfile.TemporaryDirectory() as folder:
            for path in train + files:
                (Path(folder) / path.name).symlink_to(path.resolve())
            result = benchmark.run_benchmark(folder, args.protocol, methods, dataset, cache_dir=folder, progress=False)
        print(f"\n{content}: {len(files)} files, {result.num_windows} windows")
        print(benchmark.format_l2p_over_reference(result.scores, ["interpolation", *methods], args.protocol))


if __name__ == "__main__":
    main()
