"""Depth frames to a 3D map and per-floor bird's-eye-view layers."""
