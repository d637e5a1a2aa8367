"""MotionMAE inference in numpy: the same computation as the torch model's ``complete``.

See :mod:`motionmae_core.model.motionmae` for what each step means; this
module re-does it from the exported weights, in float32, with batched matrix
products (the only Python loops run over the skeleton's joints in forward
kinematics, over a few windows at a time (a pass of them per core, side by
side), over the blocks, and over slices of the attention scores).
"""

from __future__ import annotations

import contextlib
import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

try:
    from threadpoolctl import ThreadpoolController
except ImportError:  # the extension bundles it; without it the BLAS keeps its threads and passes run in turn
    ThreadpoolController = None

from ..motion import rotations
from ..motion.skeleton import forward_kinematics
from .layers import ACTIVATIONS, MLP, Attention, LayerNorm, Linear, standardise
from .weights import RuntimeWeights

FEED_FORWARD = (0, 2)  # torch Sequential indices of Linear, GELU, Linear
THREE_LAYERS = (0, 2, 4)
# windows through the network together: a window's activations (1,365 tokens of 64 to 128 values) stay in the
# CPU's cache between layers, where a batch of 32 windows' would not, and its matrix products are large enough
WINDOWS_PER_PASS = 2


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


@functools.cache
def _blas_controller() -> ThreadpoolController:
    """What sets the BLAS's threads, found once (finding its libraries takes a tenth of a millisecond)."""
    return ThreadpoolController()


@functools.cache
def _worker_threads(workers: int) -> ThreadPoolExecutor:
    """Threads kept for the process: each keeps its scratch memory (:func:`.layers.scratch`) between calls."""
    return ThreadPoolExecutor(workers, thread_name_prefix="motionmae-runtime")


def _one_threaded_blas():
    """A one-threaded BLAS for the duration: the network's matrix products are too small for a threaded BLAS
    to gain anything (one window: 21 ms one-threaded, 24 with 2 threads, on 2 cores)."""
    if ThreadpoolController is None:
        return contextlib.nullcontext()
    return _blas_controller().limit(limits=1, user_api="blas")


class SpaceTimeBlock:
    """Each layer norm is folded into the layer it feeds (:mod:`.layers`): the tokens go in standardised."""

    def __init__(self, parameters, name: str, config, activation):
        self.divided = config.attention == "divided"
        if self.divided:
            self.temporal_attention = Attention(
                parameters, f"{name}.temporal_attention", config.heads, LayerNorm(parameters, f"{name}.temporal_norm")
            )
            self.spatial_attention = Attention(
                parameters, f"{name}.spatial_attention", config.heads, LayerNorm(parameters, f"{name}.spatial_norm")
            )
        else:
            norm = LayerNorm(parameters, f"{name}.norm")
            self.attention = Attention(parameters, f"{name}.attention", config.heads, norm)
        mlp_norm = LayerNorm(parameters, f"{name}.mlp_norm")
        self.mlp = MLP(parameters, f"{name}.mlp", FEED_FORWARD, activation, mlp_norm)

    def __call__(self, tokens: np.ndarray) -> np.ndarray:
        """Tokens (B, T, J, F), updated in place and returned."""
        b, t, j, f = tokens.shape
        if self.divided:
            tokens += self.temporal_attention(standardise(tokens), axis=1)  # over time, for every joint
            tokens += self.spatial_attention(standardise(tokens), axis=2)  # over joints, for every frame
        else:
            all_tokens = standardise(tokens).reshape(b, 1, t * j, f)
            tokens += self.attention(all_tokens, axis=2).reshape(b, t, j, f)
        tokens += self.mlp(standardise(tokens))
        return tokens


class PrototypeResidualBlock:
    def __init__(self, parameters, name: str, activation):
        self.temporal_mlp = MLP(parameters, f"{name}.temporal_mlp", FEED_FORWARD, activation)
        self.spatial_mlp = MLP(parameters, f"{name}.spatial_mlp", FEED_FORWARD, activation)
        self.norm = LayerNorm(parameters, f"{name}.norm")

    def __call__(self, tokens: np.ndarray) -> np.ndarray:
        """Tokens (B, T, J, F) -> new tokens; the input is changed."""
        temporal_prototype = tokens.mean(axis=1)  # (B, J, F)
        spatial_prototype = tokens.mean(axis=2)  # (B, T, F)
        tokens += self.temporal_mlp(temporal_prototype)[:, None]
        tokens += self.spatial_mlp(spatial_prototype)[:, :, None]
        return self.norm(tokens)


class RuntimeModel:
    """A MotionMAE model the engine can run without torch (its model protocol)."""

    def __init__(self, weights: RuntimeWeights):
        config, parameters = weights.config, weights.parameters
        activation = ACTIVATIONS[weights.activation]
        self.config = config
        self.window_length = config.window_length
        self.frame_time = config.frame_time
        self.skeleton = weights.skeleton
        self.position_mean = weights.statistics["position_mean"]  # (J, 3)
        self.position_std = weights.statistics["position_std"]
        self.rotation_mean = weights.statistics["rotation_mean"]  # (J, 6)
        self.rotation_std = weights.statistics["rotation_std"]

        self.token_embedding = Linear(parameters, "token_embedding")
        self.mask_embedding = parameters["mask_embedding"]
        self.joint_embedding = parameters["joint_embedding"]
        self.frame_embedding = parameters["frame_embedding"]
        self.blocks = []
        for index in range(config.depth):
            self.blocks.append(SpaceTimeBlock(parameters, f"blocks.{2 * index}", config, activation))
            self.blocks.append(PrototypeResidualBlock(parameters, f"blocks.{2 * index + 1}", activation))
        self.norm = LayerNorm(parameters, "norm")
        if config.uses_kinematics:
            self.position_block = MLP(parameters, "position_block", THREE_LAYERS, activation)
            self.ik_block = MLP(parameters, "ik_block", THREE_LAYERS, activation)
        else:
            self.position_head = Linear(parameters, "position_head")
            self.rotation_head = Linear(parameters, "rotation_head")

    def complete(
        self, root_positions: np.ndarray, local_quaternions: np.ndarray, known: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fills a batch of windows in the canonical frame: root positions (B, T, 3), local
        quaternions (B, T, J, 4) and known (B, T, J) bool, T <= window_length. Returns
        (root_positions, local_quaternions) of the input's dtype and shape; known values (the root
        position where joint 0 is known) come back unchanged; unknown values are the first guess
        to correct, as in the torch model's ``complete``."""
        root_in = np.asarray(root_positions)
        quaternions_in = np.asarray(local_quaternions)
        known = np.asarray(known, dtype=bool)
        batch, frames = root_in.shape[:2]
        expected = (batch, frames, self.skeleton.num_joints)
        if root_in.shape != (batch, frames, 3) or quaternions_in.shape != (*expected, 4) or known.shape != expected:
            raise ValueError(
                f"complete() wants root positions (B, T, 3), quaternions (B, T, {expected[2]}, 4) and known "
                f"(B, T, {expected[2]}); got {root_in.shape}, {quaternions_in.shape}, {known.shape}"
            )
        if frames > self.window_length:
            raise ValueError(f"windows of {frames} frames are longer than the model's {self.window_length}")

        root = root_in.astype(np.float32)
        quaternions = quaternions_in.astype(np.float32)
        matrices = rotations.quaternion_to_matrix(quaternions)
        _, global_positions = forward_kinematics(matrices, root, self.skeleton)
        rotation_6d = rotations.matrix_to_rotation_6d(matrices)
        global_positions = global_positions.astype(np.float32)
        completed_6d = np.empty_like(rotation_6d)
        completed_root = np.empty_like(root)

        def reconstruct(part: slice) -> None:
            completed_6d[part], completed_root[part] = self._reconstruct(
                root[part], rotation_6d[part], global_positions[part], known[part]
            )

        # enough passes for every core, where the batch has the windows for it
        cores = _cores()
        per_pass = max(1, min(WINDOWS_PER_PASS, batch // cores))
        passes = [slice(first, first + per_pass) for first in range(0, batch, per_pass)]
        workers = min(len(passes), cores) if ThreadpoolController is not None else 1
        with _one_threaded_blas():
            if workers > 1:
                # One pass per core, each with the one-threaded BLAS: numpy's elementwise steps (exponentials,
                # divisions, layer norms) use one core each, so passes side by side keep every core busy
                # (2 cores: 12 ms a window at batch 32 and 20 at batch 2, against 22 and 28 one pass at a time)
                list(_worker_threads(workers).map(reconstruct, passes))
            else:
                for part in passes:
                    reconstruct(part)

        filled = rotations.rotation_6d_to_quaternion(completed_6d)
        # the hemisphere of the value given there (an engine's first guess), for continuous keys
        filled = np.where((filled * quaternions).sum(-1, keepdims=True) < 0, -filled, filled)
        filled = np.where(known[..., None], quaternions_in, filled.astype(quaternions_in.dtype))
        filled_root = np.where(known[..., :1], root_in, completed_root.astype(root_in.dtype))
        return filled_root, filled

    def _reconstruct(self, root_positions, rotation_6d, global_positions, known):
        """The network: features -> tokens -> blocks -> decoder -> completed local 6D rotations
        (B, T, J, 6) and root positions (B, T, 3); known values kept, the first guess at hidden
        tokens corrected."""
        frames = rotation_6d.shape[1]
        given_positions = (global_positions - self.position_mean) / self.position_std
        given_6d = (rotation_6d - self.rotation_mean) / self.rotation_std
        tokens = self.token_embedding(np.concatenate([given_positions, given_6d], axis=-1))
        tokens = np.where(known[..., None], tokens, tokens + self.mask_embedding)
        tokens = tokens + self.joint_embedding + self.frame_embedding[:frames, None]
        for block in self.blocks:
            tokens = block(tokens)
        tokens = self.norm(tokens)

        if self.config.uses_kinematics:
            normalised_positions = given_positions + self.position_block(tokens)
            inverse_kinematics = self.ik_block(np.concatenate([tokens, normalised_positions], axis=-1))
            rotation_change = inverse_kinematics[..., :6]
            root_change = inverse_kinematics[:, :, 0, 6:]
        else:
            rotation_change = self.rotation_head(tokens)
            root_change = self.position_head(tokens[:, :, 0])  # only the root's position is used
        predicted_6d = rotation_6d + rotation_change * self.rotation_std
        predicted_root = root_positions + root_change * self.position_std[0]
        completed_6d = np.where(known[..., None], rotation_6d, predicted_6d)
        completed_root = np.where(known[..., :1], root_positions, predicted_root)
        return completed_6d, completed_root
