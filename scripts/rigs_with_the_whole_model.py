"""The rig benchmark with the model's corrections kept whole: what the held-out check and the change ratio
take away, and whether a better gate could reach what the model's raw fill does.

    .venv/bin/python scripts/rigs_with_the_whole_model.py [--eased] [--model M.npz] -- [rig_benchmark options]

Every weight the engine gives the model's correction (held-out share, caps, change ratio) is 1; on another
body the correction still grows from each key over the engine's ramp with ``--eased``, else it is applied
from the key on. Measured in session 19 on the 27 third-party clips: eased, a median of 0.79x / 0.92x /
1.01x Blender's Bezier at k = 5 / 10 / 20, the model's fill over its first guess's (Spline Interpolation's)
1.00x / 1.01x / 1.06x; not eased, 0.88x / 1.38x / 1.33x: the model adds nothing to its guess on these
motions. Eased, at k = 10 / 20, the fill over the guess's is 1.04x / 1.12x for session 11's Bandai-Namco-2 model
(`--model` its export, models/motionmae-small-bn2.pt), 1.00x / 1.02x for its fine-tuning on both Bandai-Namco
train splits alone (models/motionmae-small-bn2-bn1-candidate.pt): more motion took it from worse than its guess
to level. Engine internals (and with ``--model`` the add-on's shipped model) are replaced for the run, so this
is a diagnostic, not a method.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from motionmae_core import runtime
from motionmae_core.motion import engine


def keep_the_whole_correction(eased: bool) -> None:
    engine.HeldOutEvidence.root_weight = lambda self, mean_change: 1.0
    engine.HeldOutEvidence.pose_weight = lambda self, mean_change: 1.0
    engine._proportion_weight = lambda change_ratio: 1.0
    if not eased:
        engine.ramped_from_the_keys = lambda step, turn, known, scale=1.0, ramp_frames=None: (step, turn)


def main(argv: list[str]) -> int:
    options, benchmark_options = (
        (argv[: argv.index("--")], argv[argv.index("--") + 1 :]) if "--" in argv else (argv, [])
    )
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--eased", action="store_true", help="on another body, ease the correction in from the keys")
    parser.add_argument("--model", type=Path, help="exported weights (.npz) to fill with instead of the shipped model")
    args = parser.parse_args(options)
    keep_the_whole_correction(args.eased)
    if args.model is not None:
        runtime.shipped_model_path = lambda: args.model  # what the add-on (and so the benchmark) fills with
    from blender_addon import rig_benchmark  # imports bpy: after the replacement, as the engine is shared

    return rig_benchmark.main(benchmark_options)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
