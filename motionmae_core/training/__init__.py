"""Training MotionMAE: the phase module, pre-training and fine-tuning (:mod:`.stages`), on the CPU, a GPU or
under ``torchrun``."""
