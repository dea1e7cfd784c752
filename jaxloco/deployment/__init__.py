"""Deployment: export to policy.npz and the numpy-only runner (importable without JAX)."""
