"""Configurations of the model, its phase module and its training, with named sizes.

``tiny`` is for tests (a training step in milliseconds), ``small`` is the model
the project ships (trained within about 90 minutes on 2 CPU cores, all stages
together) and ``paper`` is a larger model for a GPU.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

ATTENTION_KINDS = ("divided", "joint")
# B: linear heads straight from the encoder; K: position block, IK block and forward kinematics;
# +P: the phase loss of a frozen periodic autoencoder (docs/method.md, the paper's decoder ablation)
DECODERS = ("B", "K", "B+P", "K+P")


@dataclass(frozen=True)
class PhaseConfig:
    """The periodic autoencoder (DeepPhase) that gives every frame its phase features."""

    channels: int = 5  # latent curves, each with its own amplitude, frequency, bias and phase shift
    window: int = 31  # frames of velocity around the centre frame it sees (odd; about 1 s at 30 fps)

    def __post_init__(self):
        if self.channels < 1 or self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"phase module needs channels >= 1 and an odd window >= 3, got {self}")


@dataclass(frozen=True)
class ModelConfig:
    window_length: int = 65  # frames a window holds, the size of the temporal embedding
    width: int = 64  # F, the token size
    depth: int = 4  # ST blocks; each is followed by an STPR block
    heads: int = 4
    mlp_ratio: int = 4  # hidden width of the MLPs, in multiples of the token size
    attention: str = "divided"  # divided: over time per joint, then over joints per frame; joint: over all tokens
    decoder: str = "K+P"
    phase: PhaseConfig = field(default_factory=PhaseConfig)
    # frames per second of the motion it was trained on: the engine fills takes of other rates at this one
    # (None: unknown, as in files written before it was recorded; takes are then filled frame for frame)
    frame_rate: float | None = None

    def __post_init__(self):
        if self.attention not in ATTENTION_KINDS:
            raise ValueError(f"attention must be one of {ATTENTION_KINDS}, got {self.attention!r}")
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {DECODERS}, got {self.decoder!r}")
        if self.width % self.heads:
            raise ValueError(f"width {self.width} is not a multiple of heads {self.heads}")

    @property
    def uses_kinematics(self) -> bool:
        return self.decoder.startswith("K")

    @property
    def frame_time(self) -> float | None:
        return 1.0 / self.frame_rate if self.frame_rate else None

    @property
    def uses_phase(self) -> bool:
        return self.decoder.endswith("+P")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> ModelConfig:
        values = dict(values)
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown model settings: {', '.join(sorted(unknown))}")
        if "phase" in values:
            values["phase"] = PhaseConfig(**values["phase"])
        return cls(**values)


MODEL_SIZES = {
    "tiny": ModelConfig(width=32, depth=1, heads=2, mlp_ratio=2, phase=PhaseConfig(channels=4, window=15)),
    "small": ModelConfig(width=64, depth=4, heads=4, mlp_ratio=2),
    "paper": ModelConfig(width=256, depth=6, heads=8, mlp_ratio=4, attention="joint"),
}


def model_config(size: str, **changes) -> ModelConfig:
    """A named size (``tiny``, ``small``, ``paper``) with some settings changed."""
    if size not in MODEL_SIZES:
        raise ValueError(f"unknown model size {size!r}; choose one of {sorted(MODEL_SIZES)}")
    return replace(MODEL_SIZES[size], **changes)
