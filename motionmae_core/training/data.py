"""The training data as tensors of windows: BVH folders, clip packs or Human3.6M, with validation files held
out, and the statistics the model normalises by."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed

from ..data import h36m_windows, windows
from ..model import rotations_torch
from ..model.kinematics_torch import forward_kinematics
from ..model.motionmae import FeatureStatistics
from ..model.phase import motion_curves
from ..motion.skeleton import Skeleton

VALIDATION_FILE_STRIDE = 20  # every 20th file of the train split is held out for validation
VALIDATION_WINDOWS = 256


@dataclass
class WindowData:
    """Training windows as float32 tensors on one device."""

    root_positions: torch.Tensor  # (N, W, 3)
    local_quaternions: torch.Tensor  # (N, W, J, 4)

    def __len__(self) -> int:
        return self.root_positions.shape[0]

    def subset(self, index) -> WindowData:
        return WindowData(self.root_positions[index], self.local_quaternions[index])

    def to(self, device) -> WindowData:
        return WindowData(self.root_positions.to(device), self.local_quaternions.to(device))


@dataclass
class TrainingData:
    skeleton: Skeleton
    train: WindowData
    validation: WindowData
    description: dict  # where the data came from, for the checkpoint

    @property
    def is_h36m(self) -> bool:
        return self.description["dataset"] == H36M


H36M = "h36m"  # Human3.6M exponential maps (h3.6m/dataset): the H36M-PRED skeleton and splits
TRAINING_DATASETS = (*windows.DATASETS, H36M)


def load_training_data(
    data_dir, window: int, offset: int, dataset: str | None = None, progress: bool = True, faster=()
) -> TrainingData:
    """The train split of ``data_dir`` in windows: a BVH folder (or several, on one skeleton: a sequence
    of folders) with every 20th file of each held out for validation, or (``dataset="h36m"``)
    Human3.6M's train subjects with S11 for validation. A BVH folder's train files are also windowed
    played each of ``faster``'s times as fast (:func:`.windows.played_faster`); validation stays at the
    files' own pace."""
    if dataset == H36M:
        train = h36m_windows.load_h36m_windows(
            data_dir, h36m_windows.TRAIN_SUBJECTS, window, offset, phases=h36m_windows.TRAINING_PHASES
        )
        kept_apart = h36m_windows.load_h36m_windows(data_dir, h36m_windows.VALIDATION_SUBJECTS, window, offset)
        validation_files = "subject " + ", ".join(h36m_windows.VALIDATION_SUBJECTS)
        skeleton = train.skeleton
        root_positions = np.concatenate([train.root_positions, kept_apart.root_positions]).astype(np.float32)
        local_quaternions = np.concatenate([train.local_quaternions, kept_apart.local_quaternions]).astype(np.float32)
        held_out = np.arange(len(root_positions)) >= len(train)
        data_dirs, datasets = [data_dir], [H36M]
        frame_rate = float(h36m_windows.FRAME_RATE_HZ)
    else:
        data_dirs = [data_dir] if isinstance(data_dir, str | os.PathLike) else list(data_dir)
        # float32 part by part: the float64 windows of all parts at once would need twice the memory
        root_parts, quaternion_parts, held_out = [], [], []
        for speed in (1.0, *faster):
            for folder in data_dirs:
                part = windows.load_windows(
                    folder, "train", window, offset, dataset, progress=progress and speed == 1.0, speed=speed
                )
                if not root_parts:
                    skeleton, frame_time = part.skeleton, part.frame_time
                windows.check_same_skeleton(skeleton, part.skeleton, str(folder), str(data_dirs[0]))
                validation_file = part.file_index % VALIDATION_FILE_STRIDE == 0
                kept = np.ones(len(part), dtype=bool) if speed == 1.0 else ~validation_file
                root_parts.append(part.root_positions[kept].astype(np.float32))
                quaternion_parts.append(part.local_quaternions[kept].astype(np.float32))
                held_out.append(validation_file[kept] & (speed == 1.0))
                del part
        root_positions, local_quaternions = np.concatenate(root_parts), np.concatenate(quaternion_parts)
        held_out = np.concatenate(held_out)
        del root_parts, quaternion_parts
        datasets = [dataset or windows.dataset_of(folder) for folder in data_dirs]
        validation_files = f"every {VALIDATION_FILE_STRIDE}th train file"
        frame_rate = round(1.0 / frame_time, 3)
    if held_out.all() or not held_out.any():
        raise ValueError(f"{data_dir}: too few train files to hold some out for validation")
    all_windows = WindowData(torch.from_numpy(root_positions), torch.from_numpy(local_quaternions))
    validation = np.flatnonzero(held_out)
    validation = validation[np.linspace(0, len(validation) - 1, min(VALIDATION_WINDOWS, len(validation))).astype(int)]
    description = {
        "data_dir": ", ".join(str(Path(folder).resolve()) for folder in data_dirs),
        "dataset": ", ".join(datasets),
        "split": "train",
        "window": window,
        "offset": offset,
        "frame_rate": frame_rate,
        "train_windows": int((~held_out).sum()),
        "validation_windows": len(validation),
        "validation_files": validation_files,
        "faster": list(faster),
    }
    return TrainingData(
        skeleton, all_windows.subset(torch.from_numpy(~held_out)), all_windows.subset(validation), description
    )


def _chunks(data: WindowData, size: int = 256):
    for start in range(0, len(data), size):
        yield data.subset(slice(start, start + size))


def _global_motion(skeleton: Skeleton, data: WindowData):
    """Global positions (N, W, J, 3) and root rotation matrices (N, W, 3, 3) of windows."""
    matrices = rotations_torch.quaternion_to_matrix(data.local_quaternions)
    offsets = torch.as_tensor(skeleton.offsets, dtype=torch.float32, device=matrices.device)
    _, positions = forward_kinematics(matrices, data.root_positions, skeleton.parents, offsets)
    return positions, matrices[..., 0, :, :], matrices


def feature_statistics(skeleton: Skeleton, data: WindowData) -> FeatureStatistics:
    def features():
        for chunk in _chunks(data):
            positions, _, matrices = _global_motion(skeleton, chunk)
            yield positions, rotations_torch.matrix_to_rotation_6d(matrices)

    return FeatureStatistics.of(features())


def curves_of(skeleton: Skeleton, data: WindowData) -> torch.Tensor:
    """The phase module's input: motion curves (N, W - 1, J * 3) of every window."""
    curves = []
    for chunk in _chunks(data):
        positions, root_rotations, _ = _global_motion(skeleton, chunk)
        curves.append(motion_curves(positions, root_rotations))
    return torch.cat(curves)


def curve_windows(curves: torch.Tensor, window: int, count: int, generator) -> torch.Tensor:
    """``count`` random windows (count, J * 3, window) of curves (N, L, J * 3)."""
    clip = torch.randint(curves.shape[0], (count, 1), generator=generator).to(curves.device)
    start = torch.randint(curves.shape[1] - window + 1, (count, 1), generator=generator).to(curves.device)
    return curves[clip, start + torch.arange(window, device=curves.device)].transpose(1, 2)
