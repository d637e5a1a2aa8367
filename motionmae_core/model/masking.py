"""Which tokens a window shows the model: known masks (B, T, J), True = known.

Pre-training hides every (frame, joint) token independently; fine-tuning
uses the patterns the model meets at inference: in-betweening (LAFAN1
protocol), prediction, and an animator's sparse, uneven keys. Every function
draws from the given generator, so a seeded generator gives the same masks.

A training stage's masks (:data:`STAGE_MASKS`) come with a second mask, the
tokens whose errors the losses count: all of them, except the frames after
an in-betweening window's target, which stand for the padding an engine
adds to a short clip and throws away.
"""

from __future__ import annotations

import torch

from ..motion.framing import CONTEXT_FRAMES

TRANSITION_LENGTHS = (5, 45)
# fine-tuning mixture: one model serves in-betweening, keyframe infill and prediction; fine-tuned on
# 55 / 35 / 10 instead, a model had 1-4 % less in-betweening L2P but 2-5 % more keyframe L2P and
# 1-2 % more prediction error (MODEL_CARD.md)
FINETUNE_MIXTURE = {"inbetweening": 0.45, "keyframes": 0.4, "prediction": 0.15}


def random_mask(batch: int, frames: int, joints: int, ratio: float = 0.5, generator=None) -> torch.Tensor:
    """Unstructured space-time masking: every token is hidden with probability ``ratio``."""
    return torch.rand(batch, frames, joints, generator=generator) >= ratio


def inbetweening_mask(
    batch: int, frames: int, joints: int, transition_lengths=TRANSITION_LENGTHS, generator=None
) -> torch.Tensor:
    """First 10 frames and the target frame after a transition of n frames (n drawn per window
    from ``transition_lengths``, inclusive) are known; every joint of the transition is hidden,
    and so is everything after the target (the part of a window an engine pads)."""
    longest = min(transition_lengths[1], frames - CONTEXT_FRAMES - 1)
    if longest < transition_lengths[0]:
        raise ValueError(f"a window of {frames} frames is too short for transitions of {transition_lengths}")
    transition = torch.randint(transition_lengths[0], longest + 1, (batch, 1), generator=generator)
    frame = torch.arange(frames)
    known_frames = (frame < CONTEXT_FRAMES) | (frame == CONTEXT_FRAMES + transition)
    return known_frames[:, :, None].expand(batch, frames, joints).clone()


def prediction_mask(batch: int, frames: int, joints: int, past_frames=(5, 50), generator=None) -> torch.Tensor:
    """The first k frames are known (k drawn per window from ``past_frames``, inclusive), the future is hidden."""
    longest = min(past_frames[1], frames - 1)
    past = torch.randint(past_frames[0], longest + 1, (batch, 1), generator=generator)
    known_frames = torch.arange(frames) < past
    return known_frames[:, :, None].expand(batch, frames, joints).clone()


def keyframe_mask(
    batch: int,
    frames: int,
    joints: int,
    spacing=(2, 20),
    partial_key_probability: float = 0.3,
    generator=None,
) -> torch.Tensor:
    """An animator's blocking: keys on the first and last frame and about every k frames between
    (k drawn per window from ``spacing``, each gap between 0.5k and 1.5k); a key is partial with
    probability ``partial_key_probability``, keying each joint with probability 1/2."""
    spacing_per_window = torch.randint(spacing[0], spacing[1] + 1, (batch, 1), generator=generator).float()
    most_keys = frames // max(1, int(0.5 * spacing[0])) + 1
    gaps = (spacing_per_window * (0.5 + torch.rand(batch, most_keys, generator=generator))).round().clamp_min(1)
    key_frames = torch.cumsum(gaps, dim=1).long() - gaps[:, :1].long()  # the first key at frame 0
    keyed = torch.zeros(batch, frames + 1, dtype=torch.bool)
    keyed.scatter_(1, key_frames.clamp_max(frames), True)
    keyed = keyed[:, :frames]
    keyed[:, -1] = True

    partial = torch.rand(batch, frames, 1, generator=generator) < partial_key_probability
    joint_keyed = torch.rand(batch, frames, joints, generator=generator) < 0.5
    return keyed[:, :, None] & (~partial | joint_keyed)


def up_to_last_key(known: torch.Tensor) -> torch.Tensor:
    """(B, T, J) bool: the frames at or before the last frame where anything is known."""
    frame = torch.arange(known.shape[1], device=known.device)
    last_key = torch.where(known.any(-1), frame, -1).amax(dim=1, keepdim=True)
    return (frame <= last_key)[..., None].expand_as(known)


def finetune_mask(batch: int, frames: int, joints: int, generator=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Per window, one pattern of :data:`FINETUNE_MIXTURE`, drawn with its probability: the known
    mask and the scored one (everything but an in-betweening window's frames after its target)."""
    patterns = {"inbetweening": inbetweening_mask, "keyframes": keyframe_mask, "prediction": prediction_mask}
    masks = torch.stack([patterns[name](batch, frames, joints, generator=generator) for name in FINETUNE_MIXTURE])
    probabilities = torch.tensor(list(FINETUNE_MIXTURE.values()))
    kind = torch.multinomial(probabilities, batch, replacement=True, generator=generator)
    known = masks[kind, torch.arange(batch)]
    inbetweening = kind == list(FINETUNE_MIXTURE).index("inbetweening")
    scored = torch.where(inbetweening[:, None, None], up_to_last_key(known), True)
    return known, scored


def everything_scored(mask_function):
    """A stage's mask function from a known-mask function whose every token counts in the losses."""

    def stage_masks(batch: int, frames: int, joints: int, generator=None) -> tuple[torch.Tensor, torch.Tensor]:
        known = mask_function(batch, frames, joints, generator=generator)
        return known, torch.ones_like(known)

    return stage_masks


def first_frames_known(batch: int, frames: int, joints: int, generator=None) -> torch.Tensor:
    """Prediction as the benchmarks pose it (H36M-PRED, BN2 prediction): the first 10 frames known,
    every later one hidden."""
    return prediction_mask(batch, frames, joints, (CONTEXT_FRAMES, CONTEXT_FRAMES), generator)


# the (known, scored) masks of each training stage: ``pretrain``, then ``mixture`` (the shipped model:
# in-betweening, keys and prediction) or ``prediction`` (a model for the prediction benchmarks alone)
STAGE_MASKS = {
    "pretrain": everything_scored(random_mask),
    "mixture": finetune_mask,
    "prediction": everything_scored(first_frames_known),
}
