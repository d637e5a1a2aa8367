"""``python -m motionmae_core.training`` (and ``torchrun -m motionmae_core.training``): the training commands."""

from .commands import main

main()
