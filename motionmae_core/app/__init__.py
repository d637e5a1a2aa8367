"""The command line (``motionmae``): it loads models (.pt or .npz), runs the fill job on a BVH take, the
built-in example and its plots, and puts the other packages' commands together."""
