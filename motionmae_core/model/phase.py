"""The phase module: a periodic autoencoder (DeepPhase, Starke et al. 2022).

Motion curves (joint velocities in the root's facing frame) over a short
window around a frame go through a 1D convolutional encoder to a few latent
curves; a differentiable FFT gives each curve an amplitude A, frequency F and
bias B, and a separate fully connected layer per curve gives its phase shift
S at the centre frame. The decoder rebuilds the input from the periodic
curves A sin(2 pi (F tau - S)) + B alone, so the latent curves are forced to
be periodic. Trained first and then frozen, its phase features
(A sin 2 pi S, A cos 2 pi S) per curve measure how far a generated motion's
rhythm is from the ground truth's (the phase loss).

Time is counted in frames, so frequencies are cycles per frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from ..motion.framing import FACING_AXIS
from .config import PhaseConfig


@dataclass
class PhaseParameters:
    amplitude: torch.Tensor  # (N, C)
    frequency: torch.Tensor  # (N, C), cycles per frame
    bias: torch.Tensor  # (N, C)
    shift: torch.Tensor  # (N, C), in cycles, at the centre frame

    def features(self) -> torch.Tensor:
        """(N, 2C): per curve A sin(2 pi S), then per curve A cos(2 pi S)."""
        angle = 2 * math.pi * self.shift
        return torch.cat([self.amplitude * torch.sin(angle), self.amplitude * torch.cos(angle)], dim=-1)


def motion_curves(global_positions: torch.Tensor, root_rotations: torch.Tensor) -> torch.Tensor:
    """Joint velocities in the root's facing frame: global positions (B, T, J, 3) and root
    rotation matrices (B, T, 3, 3) -> (B, T - 1, J * 3), the velocity into frame t seen from
    frame t's facing (the root's local +Y projected onto the ground, as in :mod:`..framing`)."""
    velocity = global_positions[:, 1:] - global_positions[:, :-1]
    facing_axis = torch.as_tensor(FACING_AXIS, dtype=root_rotations.dtype, device=root_rotations.device)
    facing = (root_rotations[:, 1:] @ facing_axis)[:, :, None, :]
    ground_length = torch.sqrt(facing[..., 0] ** 2 + facing[..., 2] ** 2).clamp_min(1e-6)
    cos, sin = facing[..., 0] / ground_length, facing[..., 2] / ground_length
    vx, vy, vz = velocity.unbind(-1)
    local = torch.stack([cos * vx + sin * vz, vy, cos * vz - sin * vx], dim=-1)
    return local.flatten(-2)


def curve_statistics(curves: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and standard deviation per channel of motion curves (..., J * 3); a channel that
    hardly moves gets a floor on its deviation so that it cannot blow the inputs up."""
    std, mean = torch.std_mean(curves.reshape(-1, curves.shape[-1]).double(), dim=0)
    return mean.float(), std.clamp_min(1e-2 * float(std.mean())).float()


class PeriodicAutoencoder(nn.Module):
    def __init__(self, num_joints: int, config: PhaseConfig):
        super().__init__()
        self.config = config
        curves, hidden, window = 3 * num_joints, num_joints, config.window  # DeepPhase: hidden = a third
        padding = window // 2
        self.encoder_conv1 = nn.Conv1d(curves, hidden, window, padding=padding)
        self.encoder_norm = nn.LayerNorm(window)  # over time, as DeepPhase's LN_v2
        self.encoder_conv2 = nn.Conv1d(hidden, config.channels, window, padding=padding)
        # one fully connected layer (window -> 2) per latent curve, batched
        bound = 1 / math.sqrt(window)
        self.shift_weight = nn.Parameter(torch.empty(config.channels, 2, window).uniform_(-bound, bound))
        self.shift_bias = nn.Parameter(torch.empty(config.channels, 2).uniform_(-bound, bound))
        self.decoder_conv1 = nn.Conv1d(config.channels, hidden, window, padding=padding)
        self.decoder_norm = nn.LayerNorm(window)
        self.decoder_conv2 = nn.Conv1d(hidden, curves, window, padding=padding)

        self.register_buffer("time", torch.arange(window, dtype=torch.float32) - padding, persistent=False)
        self.register_buffer("frequencies", torch.fft.rfftfreq(window)[1:].float(), persistent=False)
        # normalisation of the input curves, from the training data (kept in the checkpoint's statistics)
        self.register_buffer("curve_mean", torch.zeros(curves), persistent=False)
        self.register_buffer("curve_std", torch.ones(curves), persistent=False)

    def set_statistics(self, curve_mean: torch.Tensor, curve_std: torch.Tensor) -> None:
        self.curve_mean.copy_(torch.as_tensor(curve_mean))
        self.curve_std.copy_(torch.as_tensor(curve_std))

    def statistics(self) -> dict[str, torch.Tensor]:
        return {"curve_mean": self.curve_mean.cpu().clone(), "curve_std": self.curve_std.cpu().clone()}

    def normalise(self, windows: torch.Tensor) -> torch.Tensor:
        """Windows of curves (N, J * 3, window) -> the same in normalised units."""
        return (windows - self.curve_mean[:, None]) / self.curve_std[:, None]

    def encode(self, normalised_windows: torch.Tensor) -> PhaseParameters:
        latent = self.encoder_conv2(F.elu(self.encoder_norm(self.encoder_conv1(normalised_windows))))
        amplitude, frequency, bias = self.spectral_parameters(latent)
        shift_vector = torch.einsum("ncw,ckw->nck", latent, self.shift_weight) + self.shift_bias
        shift = torch.atan2(shift_vector[..., 1], shift_vector[..., 0]) / (2 * math.pi)
        return PhaseParameters(amplitude, frequency, bias, shift)

    def spectral_parameters(self, latent: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Latent curves (N, C, window) -> amplitude, frequency (the power-weighted mean of the
        spectrum without its DC term) and bias (the DC term), each (N, C); differentiable."""
        window = self.config.window
        spectrum = torch.fft.rfft(latent, dim=-1)
        power = spectrum.real[..., 1:] ** 2 + spectrum.imag[..., 1:] ** 2
        total_power = power.sum(-1).clamp_min(1e-8)
        frequency = (power * self.frequencies).sum(-1) / total_power
        amplitude = 2 * torch.sqrt(total_power) / window
        bias = spectrum.real[..., 0] / window
        return amplitude, frequency, bias

    def decode(self, parameters: PhaseParameters) -> torch.Tensor:
        angle = 2 * math.pi * (parameters.frequency[..., None] * self.time - parameters.shift[..., None])
        periodic = parameters.amplitude[..., None] * torch.sin(angle) + parameters.bias[..., None]
        return self.decoder_conv2(F.elu(self.decoder_norm(self.decoder_conv1(periodic))))

    def reconstruction_loss(self, windows: torch.Tensor) -> torch.Tensor:
        """Mean squared error of rebuilding windows of curves (N, J * 3, window), in normalised units."""
        normalised = self.normalise(windows)
        return F.mse_loss(self.decode(self.encode(normalised)), normalised)

    def motion_phase_features(
        self, global_positions: torch.Tensor, root_rotations: torch.Tensor, every: int = 1
    ) -> torch.Tensor:
        """Global positions (B, T, J, 3) and root rotation matrices (B, T, 3, 3) -> phase features
        (B, centres, 2C) of every ``every``-th frame whose whole window of velocities lies inside
        the clip (``every`` = 1: T - window centres)."""
        curves = motion_curves(global_positions, root_rotations)
        windows = curves.unfold(1, self.config.window, every)  # (B, centres, J * 3, window)
        features = self.encode(self.normalise(windows.flatten(0, 1))).features()
        return features.unflatten(0, windows.shape[:2])
