"""Device code of warp_boxloco: Warp kernels and functions only (imports nothing but warp and numpy)."""
