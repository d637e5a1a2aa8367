"""Training and evaluation data: Bandai-Namco and LAFAN1 BVH folders cut into windows (and clip packs),
Human3.6M, and the augmentations the training applies."""
