"""MotionMAE: a kinematics-and-phase-aware masked autoencoder for motion (docs/method.md).

Every (frame, joint) of a window is a token: the joint's global position and
local 6D rotation, normalised and embedded; a learnable mask embedding marks
the hidden tokens; spatial (joint) and temporal (frame) embeddings are added.
A spatial-temporal residual encoder (space-time attention blocks, each
followed by a prototype-residual block) mixes them, and a decoder turns every
token back into a pose: a position block, an IK block and forward kinematics
on the model's skeleton ("K"), or plain linear heads ("B").

Our one departure from docs/method.md: a hidden token is not the mask embedding
alone but the mask embedding added to the embedding of a first guess there,
a cubic curve between the keys and, beyond the outermost keys, the motion
there slowing to a stop (``baselines.first_guess``, what the engine already
computes), and the decoder predicts corrections to that guess, starting
from zero. A model trained for an hour on a CPU then starts at
interpolation's quality and learns what interpolation misses, instead of first having to learn to
interpolate (the plain form stayed worse than interpolation on short gaps
and dense keys after 70 CPU minutes).

The modules are deliberately plain so that a numpy runtime can re-implement
inference from the weights by parameter name: Linear, LayerNorm (eps 1e-5),
GELU in its tanh form, and softmax attention scaled by 1/sqrt(head size) with
explicit query / key / value / output projections; the token features are
normalised with the checkpoint's statistics and the skeleton's forward
kinematics turns the output into positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from ..motion.framing import REFERENCE_FRAME
from ..motion.skeleton import Skeleton
from . import rotations_torch
from .config import ModelConfig
from .kinematics_torch import forward_kinematics
from .phase import PeriodicAutoencoder
from .preparation import apply_transform, canonical_transform, first_guess

FEATURES_PER_TOKEN = 9  # global position (3) + local 6D rotation (6)
PHASE_LOSS_EVERY = 2  # frames between the centres of the phase loss's windows


@dataclass
class FeatureStatistics:
    """Mean and standard deviation of the token features per joint, over the training windows."""

    position_mean: torch.Tensor  # (J, 3)
    position_std: torch.Tensor  # (J, 3)
    rotation_mean: torch.Tensor  # (J, 6)
    rotation_std: torch.Tensor  # (J, 6)

    @classmethod
    def of(cls, chunks) -> FeatureStatistics:
        """From chunks of (global positions (..., J, 3), local 6D rotations (..., J, 6)), so that
        a whole training set never has to sit in memory as features. A feature that hardly varies
        gets a floor on its deviation (1% of the mean deviation of its kind)."""
        count, total, squares = 0, 0.0, 0.0
        for positions, rotation_6d in chunks:
            features = torch.cat([positions, rotation_6d], -1).double()
            features = features.reshape(-1, *features.shape[-2:])
            count += features.shape[0]
            total = total + features.sum(0)
            squares = squares + (features**2).sum(0)
        mean = total / count
        std = (squares / count - mean**2).clamp_min(0).sqrt()
        position_std, rotation_std = std[:, :3], std[:, 3:]
        return cls(
            mean[:, :3].float(),
            position_std.clamp_min(1e-2 * float(position_std.mean())).float(),
            mean[:, 3:].float(),
            rotation_std.clamp_min(1e-2 * float(rotation_std.mean())).float(),
        )

    def to_dict(self) -> dict[str, torch.Tensor]:
        return {name: torch.as_tensor(value).float().cpu().clone() for name, value in vars(self).items()}

    @classmethod
    def from_dict(cls, values: dict) -> FeatureStatistics:
        return cls(**{name: torch.as_tensor(values[name]) for name in cls.__dataclass_fields__})


@dataclass
class Reconstruction:
    """What the decoder makes of a window. Rotations and root positions are the completed motion:
    known values as given, the rest predicted."""

    positions: torch.Tensor  # (B, T, J, 3) global positions from the position block / head
    rotation_6d: torch.Tensor  # (B, T, J, 6) local rotations
    root_positions: torch.Tensor  # (B, T, 3)
    global_rotations: torch.Tensor  # (B, T, J, 3, 3), from forward kinematics ("K") or (B, T, 1, 3, 3): the root
    fk_positions: torch.Tensor | None  # (B, T, J, 3) forward kinematics of the completed motion ("K" only)


class Attention(nn.Module):
    """Multi-head self-attention over the second-to-last axis of (N, L, F)."""

    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.query = nn.Linear(width, width)
        self.key = nn.Linear(width, width)
        self.value = nn.Linear(width, width)
        self.output = nn.Linear(width, width)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        n, length, width = tokens.shape

        def split_heads(x):
            return x.view(n, length, self.heads, width // self.heads).transpose(1, 2)

        attended = F.scaled_dot_product_attention(
            split_heads(self.query(tokens)), split_heads(self.key(tokens)), split_heads(self.value(tokens))
        )
        return self.output(attended.transpose(1, 2).reshape(n, length, width))


def gelu() -> nn.GELU:
    # the tanh form: a numpy runtime computes it exactly, where the erf form needs scipy
    return nn.GELU(approximate="tanh")


def feed_forward(width: int, hidden: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width, hidden), gelu(), nn.Linear(hidden, width))


def zero_output(layer: nn.Linear) -> nn.Linear:
    """A layer that outputs zero until trained: the decoder's corrections to the first guess."""
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


def three_layers(width: int, hidden: int, out: int) -> nn.Sequential:
    """The decoder's per-token blocks: three fully connected layers."""
    return nn.Sequential(
        nn.Linear(width, hidden), gelu(), nn.Linear(hidden, hidden), gelu(), zero_output(nn.Linear(hidden, out))
    )


class SpaceTimeBlock(nn.Module):
    """A pre-norm transformer block on tokens (B, T, J, F) in the style of TimeSformer: divided
    attention (over time for every joint, then over joints for every frame) or joint attention
    (over all T * J tokens), then an MLP."""

    def __init__(self, width: int, heads: int, mlp_ratio: int, attention: str):
        super().__init__()
        self.divided = attention == "divided"
        if self.divided:
            self.temporal_norm = nn.LayerNorm(width)
            self.temporal_attention = Attention(width, heads)
            self.spatial_norm = nn.LayerNorm(width)
            self.spatial_attention = Attention(width, heads)
        else:
            self.norm = nn.LayerNorm(width)
            self.attention = Attention(width, heads)
        self.mlp_norm = nn.LayerNorm(width)
        self.mlp = feed_forward(width, mlp_ratio * width)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        b, t, j, f = tokens.shape
        if self.divided:
            per_joint = self.temporal_norm(tokens).transpose(1, 2).reshape(b * j, t, f)
            tokens = tokens + self.temporal_attention(per_joint).view(b, j, t, f).transpose(1, 2)
            per_frame = self.spatial_norm(tokens).reshape(b * t, j, f)
            tokens = tokens + self.spatial_attention(per_frame).view(b, t, j, f)
        else:
            tokens = tokens + self.attention(self.norm(tokens).reshape(b, t * j, f)).view(b, t, j, f)
        return tokens + self.mlp(self.mlp_norm(tokens))


class PrototypeResidualBlock(nn.Module):
    """STPR: the temporal prototype (mean over time, per joint) and the spatial prototype (mean
    over joints, per frame) come back as residuals broadcast over the axis they lack, so that
    every token sees a summary of the whole window: norm(G + MLP(Tproto) + MLP(Sproto))."""

    def __init__(self, width: int, mlp_ratio: int):
        super().__init__()
        self.temporal_mlp = feed_forward(width, mlp_ratio * width)
        self.spatial_mlp = feed_forward(width, mlp_ratio * width)
        self.norm = nn.LayerNorm(width)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        temporal_prototype = tokens.mean(dim=1)  # (B, J, F)
        spatial_prototype = tokens.mean(dim=2)  # (B, T, F)
        return self.norm(
            tokens + self.temporal_mlp(temporal_prototype)[:, None] + self.spatial_mlp(spatial_prototype)[:, :, None]
        )


def _ancestor_matrix(parents: np.ndarray) -> torch.Tensor:
    """(J, J) float: [a, j] = 1 where joint a is j or one of its ancestors."""
    matrix = np.eye(len(parents), dtype=np.float32)
    for joint in range(1, len(parents)):
        matrix[:, joint] += matrix[:, parents[joint]]
    return torch.from_numpy(matrix)


def masked_l1(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean absolute error over the tokens where ``mask`` (B, T, J) is True."""
    weights = mask[..., None].to(prediction.dtype)
    return ((prediction - target).abs() * weights).sum() / (weights.sum() * prediction.shape[-1]).clamp_min(1)


class MotionMAE(nn.Module):
    def __init__(self, config: ModelConfig, skeleton: Skeleton, statistics: FeatureStatistics | None = None):
        super().__init__()
        self.config = config
        self.skeleton = skeleton
        num_joints, width = skeleton.num_joints, config.width
        self.parents = [int(p) for p in skeleton.parents]
        self.register_buffer("offsets", torch.as_tensor(skeleton.offsets, dtype=torch.float32), persistent=False)
        self.register_buffer("ancestors", _ancestor_matrix(skeleton.parents), persistent=False)
        for name, size in (("position", 3), ("rotation", 6)):
            self.register_buffer(f"{name}_mean", torch.zeros(num_joints, size), persistent=False)
            self.register_buffer(f"{name}_std", torch.ones(num_joints, size), persistent=False)
        if statistics is not None:
            self.set_statistics(statistics)

        self.token_embedding = nn.Linear(FEATURES_PER_TOKEN, width)
        self.mask_embedding = nn.Parameter(0.02 * torch.randn(width))
        self.joint_embedding = nn.Parameter(0.02 * torch.randn(num_joints, width))
        self.frame_embedding = nn.Parameter(0.02 * torch.randn(config.window_length, width))
        blocks = []
        for _ in range(config.depth):
            blocks.append(SpaceTimeBlock(width, config.heads, config.mlp_ratio, config.attention))
            blocks.append(PrototypeResidualBlock(width, config.mlp_ratio))
        self.blocks = nn.ModuleList(blocks)
        self.norm = nn.LayerNorm(width)

        if config.uses_kinematics:
            self.position_block = three_layers(width, width, 3)
            # every token: its local 6D rotation; the root's token also gives the root position
            self.ik_block = three_layers(width + 3, width, 6 + 3)
        else:
            self.position_head = zero_output(nn.Linear(width, 3))
            self.rotation_head = zero_output(nn.Linear(width, 6))

    # ----- the engine's model protocol -----
    @property
    def window_length(self) -> int:
        return self.config.window_length

    @property
    def frame_time(self) -> float | None:
        """Seconds per frame of the motion it was trained on (None where the file does not say)."""
        return self.config.frame_time

    @torch.no_grad()
    def complete(self, root_positions, local_quaternions, known):
        """Fills a batch of windows in the canonical frame: root positions (B, T, 3), local
        quaternions (B, T, J, 4) and known (B, T, J) bool, numpy or torch, T <= window_length.
        Where a value is not known it is the first guess the model corrects (the engine's
        ``baselines.first_guess``), put in the canonical frame with the rest. Returns
        (root_positions, local_quaternions) of the same kind, dtype and shape; known values (the
        root position where joint 0 is known) come back unchanged."""
        as_numpy = isinstance(root_positions, np.ndarray)
        root_in = torch.as_tensor(root_positions)
        quaternions_in = torch.as_tensor(local_quaternions)
        known = torch.as_tensor(known, dtype=torch.bool)
        batch, frames = root_in.shape[:2]
        expected = (batch, frames, self.skeleton.num_joints)
        if root_in.shape != (batch, frames, 3) or quaternions_in.shape != (*expected, 4) or known.shape != expected:
            raise ValueError(
                f"complete() wants root positions (B, T, 3), quaternions (B, T, {expected[2]}, 4) and known "
                f"(B, T, {expected[2]}); got {tuple(root_in.shape)}, {tuple(quaternions_in.shape)}, "
                f"{tuple(known.shape)}"
            )
        if frames > self.window_length:
            raise ValueError(f"windows of {frames} frames are longer than the model's {self.window_length}")

        device = self.offsets.device
        root = root_in.to(device, torch.float32)
        quaternions = quaternions_in.to(device, torch.float32)
        known_device = known.to(device)
        rotation_6d, global_positions = self.motion_features(root, quaternions)
        output = self(root, rotation_6d, global_positions, known_device)
        filled = rotations_torch.rotation_6d_to_quaternion(output.rotation_6d)
        # the hemisphere of the value given there (an engine's first guess), for continuous keys
        filled = torch.where((filled * quaternions).sum(-1, keepdim=True) < 0, -filled, filled)

        filled = filled.cpu().to(quaternions_in.dtype)
        filled_root = output.root_positions.cpu().to(root_in.dtype)
        filled = torch.where(known[..., None], quaternions_in, filled)
        filled_root = torch.where(known[..., :1], root_in, filled_root)
        if as_numpy:
            return filled_root.numpy(), filled.numpy()
        return filled_root, filled

    # ----- features, statistics -----
    def motion_features(self, root_positions: torch.Tensor, local_quaternions: torch.Tensor):
        """Root positions (B, T, 3), local quaternions (B, T, J, 4) -> local 6D rotations (B, T, J, 6)
        and global positions (B, T, J, 3) by forward kinematics on the model's skeleton."""
        matrices = rotations_torch.quaternion_to_matrix(local_quaternions)
        _, global_positions = forward_kinematics(matrices, root_positions, self.parents, self.offsets)
        return rotations_torch.matrix_to_rotation_6d(matrices), global_positions

    def set_statistics(self, statistics: FeatureStatistics) -> None:
        for name, value in vars(statistics).items():
            getattr(self, name).copy_(torch.as_tensor(value))

    def statistics(self) -> FeatureStatistics:
        return FeatureStatistics(self.position_mean, self.position_std, self.rotation_mean, self.rotation_std)

    def normalise_positions(self, positions: torch.Tensor) -> torch.Tensor:
        return (positions - self.position_mean) / self.position_std

    def positions_fixed(self, known: torch.Tensor) -> torch.Tensor:
        """(B, T, J) bool: tokens whose global position the known values fix (the joint and all its
        ancestors known)."""
        return ((~known).to(self.ancestors.dtype) @ self.ancestors) == 0

    # ----- the network -----
    def forward(
        self,
        root_positions: torch.Tensor,
        rotation_6d: torch.Tensor,
        global_positions: torch.Tensor,
        known: torch.Tensor,
    ) -> Reconstruction:
        """Root positions (B, T, 3), local 6D rotations (B, T, J, 6), global positions (B, T, J, 3)
        and known (B, T, J) bool -> the reconstruction. At hidden tokens the values are the first
        guess that the decoder corrects (:meth:`prepare` makes it in training, the engine at
        inference)."""
        frames = rotation_6d.shape[1]
        given_positions = self.normalise_positions(global_positions)
        given_6d = (rotation_6d - self.rotation_mean) / self.rotation_std
        tokens = self.token_embedding(torch.cat([given_positions, given_6d], -1))
        tokens = torch.where(known[..., None], tokens, tokens + self.mask_embedding)
        tokens = tokens + self.joint_embedding + self.frame_embedding[:frames, None]
        for block in self.blocks:
            tokens = block(tokens)
        tokens = self.norm(tokens)

        if self.config.uses_kinematics:
            normalised_positions = given_positions + self.position_block(tokens)
            inverse_kinematics = self.ik_block(torch.cat([tokens, normalised_positions], -1))
            rotation_change = inverse_kinematics[..., :6]
            root_change = inverse_kinematics[:, :, 0, 6:]
        else:
            position_change = self.position_head(tokens)
            normalised_positions = given_positions + position_change
            rotation_change = self.rotation_head(tokens)
            root_change = position_change[:, :, 0]
        positions = normalised_positions * self.position_std + self.position_mean
        predicted_6d = rotation_6d + rotation_change * self.rotation_std
        predicted_root = root_positions + root_change * self.position_std[0]

        completed_6d = torch.where(known[..., None], rotation_6d, predicted_6d)
        completed_root = torch.where(known[..., :1], root_positions, predicted_root)
        if self.config.uses_kinematics:
            global_rotations, fk_positions = forward_kinematics(
                rotations_torch.rotation_6d_to_matrix(completed_6d), completed_root, self.parents, self.offsets
            )
        else:
            global_rotations = rotations_torch.rotation_6d_to_matrix(completed_6d[:, :, :1])
            fk_positions = None
        return Reconstruction(positions, completed_6d, completed_root, global_rotations, fk_positions)

    def prepare(self, root_positions: torch.Tensor, local_quaternions: torch.Tensor, known: torch.Tensor):
        """Ground-truth windows (B, T, 3), (B, T, J, 4) under a known mask (B, T, J) -> (the first
        guess, the ground truth) as (root positions, local quaternions) pairs, both in the
        canonical frame of the guess: what the engine would hand the model, and what it should
        give back."""
        guess = first_guess(root_positions, local_quaternions, known)
        reference_frame = min(REFERENCE_FRAME, root_positions.shape[1] - 1)
        offset, turn = canonical_transform(guess[0], guess[1][:, :, 0], reference_frame)
        return apply_transform(*guess, offset, turn), apply_transform(root_positions, local_quaternions, offset, turn)

    def reconstruct(self, root_positions: torch.Tensor, local_quaternions: torch.Tensor, known: torch.Tensor):
        """Ground-truth windows under a known mask -> (the reconstruction, the ground truth's local
        6D rotations and global positions), both in the canonical frame of the first guess."""
        (guess_root, guess_quaternions), (root, quaternions) = self.prepare(root_positions, local_quaternions, known)
        output = self(guess_root, *self.motion_features(guess_root, guess_quaternions), known)
        return output, *self.motion_features(root, quaternions)

    def losses(
        self,
        root_positions: torch.Tensor,
        local_quaternions: torch.Tensor,
        known: torch.Tensor,
        phase_model: PeriodicAutoencoder | None = None,
        scored: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """The unweighted losses of one batch of ground-truth windows under a known mask: L1 on the
        positions and the rotations (6D) of hidden tokens; for "K" L1 on the forward kinematics of
        the completed motion where the known values do not fix it; L1 on that motion's
        frame-to-frame steps (the positions of "B" where not fixed); for "+P" the mean squared
        error between the frozen phase module's features of that motion and of the ground truth.
        ``scored`` (B, T, J) bool, all True when left out, limits every term but the phase loss to
        its tokens (a training window's padding is not scored)."""
        output, rotation_6d, global_positions = self.reconstruct(root_positions, local_quaternions, known)
        if scored is None:
            scored = torch.ones_like(known)
        hidden = ~known & scored
        target_positions = self.normalise_positions(global_positions)
        losses = {
            "position": masked_l1(self.normalise_positions(output.positions), target_positions, hidden),
            "rotation": masked_l1(output.rotation_6d, rotation_6d, hidden),
        }
        fixed = self.positions_fixed(known)
        if self.config.uses_kinematics:
            motion_positions = output.fk_positions
            losses["fk"] = masked_l1(self.normalise_positions(motion_positions), target_positions, ~fixed & scored)
        else:
            motion_positions = torch.where(fixed[..., None], global_positions, output.positions)
        # the frame-to-frame motion: an error that is small at every frame can still jitter
        # between frames, which the position losses hardly see and an animator sees at once
        motion_steps = torch.diff(self.normalise_positions(motion_positions), dim=1)
        moved = ~(fixed[:, 1:] & fixed[:, :-1]) & scored[:, 1:]
        losses["velocity"] = masked_l1(motion_steps, torch.diff(target_positions, dim=1), moved)
        if self.config.uses_phase:
            if phase_model is None:
                raise ValueError(f"decoder {self.config.decoder!r} needs the phase module for its loss")
            # every other frame's window: the windows overlap all but a frame, and the convolutions
            # of every frame's were a seventh of a training step for a loss that weighs 0.1
            with torch.no_grad():
                target_phase = phase_model.motion_phase_features(
                    global_positions, rotations_torch.rotation_6d_to_matrix(rotation_6d[:, :, 0]), PHASE_LOSS_EVERY
                )
            phase = phase_model.motion_phase_features(
                motion_positions, output.global_rotations[:, :, 0], PHASE_LOSS_EVERY
            )
            losses["phase"] = F.mse_loss(phase, target_phase)
        return losses
