"""Motion in numpy, torch-free: what the Blender add-on runs, shipped in the extension whole.

Rotations and skeletons, the canonical frame, the first guess between keys
(baselines), the engine (``engine.fill_motion``: known keys in, completed
motion out), bone names and retargeting between a rig and the model's
skeleton, the BVH format, and stopping on a signal. Nothing here imports
torch or bpy.
"""
