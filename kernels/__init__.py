"""Warp kernels of oclwarp: arithmetic only; the host code in oclwarp/ orchestrates."""
