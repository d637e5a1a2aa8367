"""Pictures of a fill: a joint's trajectory against the alternatives, and a strip of poses."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never needs a display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..motion.skeleton import Motion  # noqa: E402

COLOURS = {"ground truth": "0.55", "interpolation": "tab:orange", "MotionMAE": "tab:blue"}


def _across_and_up(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's horizontal coordinate along the direction in which the body's limbs
    spread most (a walk seen from the side, a wave from the front), and its height."""
    relative = positions[..., [0, 2]] - positions[:, :1, [0, 2]]
    flat = relative.reshape(-1, 2)
    _, _, axes = np.linalg.svd(flat - flat.mean(0), full_matrices=False)
    direction = axes[0]
    return positions[..., 0] * direction[0] + positions[..., 2] * direction[1], positions[..., 1]


def _frames_to_show(num_frames: int, key_frames: np.ndarray, poses: int) -> np.ndarray:
    """The keys and the frames half-way between them when there are few keys, else evenly spaced frames."""
    if 1 < len(key_frames) <= poses // 2 + 1:
        middles = (key_frames[:-1] + key_frames[1:]) // 2
        return np.unique(np.concatenate([key_frames, middles]))
    return np.unique(np.linspace(0, num_frames - 1, poses).round().astype(int))


def plot_fill(
    path: str | Path, fills: dict[str, Motion], known: np.ndarray, joint: str, title: str = "", poses: int = 9
) -> Path:
    """Writes a PNG: top, ``joint``'s height over time for every motion in ``fills``
    (label -> motion), keys marked; bottom, a side-view strip of stick figures of
    the first motion (usually the model's fill) with keyed poses in black."""
    path = Path(path)
    first = next(iter(fills.values()))
    skeleton = first.skeleton
    joint_index = skeleton.index(joint)
    key_frames = np.flatnonzero(known.any(axis=1))
    frames = np.arange(first.num_frames)

    figure, (curve_axes, strip_axes) = plt.subplots(2, 1, figsize=(12, 7), gridspec_kw={"height_ratios": [1, 1.2]})
    for label, motion in fills.items():
        height = motion.global_positions()[:, joint_index, 1]
        curve_axes.plot(frames, height, label=label, color=COLOURS.get(label), lw=2 if label == "MotionMAE" else 1.5)
    height = first.global_positions()[:, joint_index, 1]
    curve_axes.plot(key_frames, height[key_frames], "ko", ms=4, label="keys")
    curve_axes.set(xlabel="frame", ylabel=f"{joint} height", title=title or f"{first.name}: {joint}")
    curve_axes.legend(loc="best", fontsize=8)
    curve_axes.grid(alpha=0.3)

    shown = _frames_to_show(first.num_frames, key_frames, poses)
    positions = first.global_positions()
    forward, up = _across_and_up(positions)
    spacing = 1.2 * (up.max() - up.min())
    for slot, frame in enumerate(shown):
        colour = "black" if frame in key_frames else COLOURS["MotionMAE"]
        x = forward[frame] - forward[frame, 0] + slot * spacing
        for child, parent in enumerate(skeleton.parents):
            if parent >= 0:
                strip_axes.plot([x[parent], x[child]], [up[frame, parent], up[frame, child]], color=colour, lw=2)
        strip_axes.text(x[0], up.min() - 0.08 * spacing, f"{frame}", ha="center", fontsize=8)
    strip_axes.set_aspect("equal")
    strip_axes.axis("off")
    strip_axes.set_title("poses (black: keyed, blue: filled)", fontsize=9)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
