"""Sparkle: point-aligned skeleton tracking, skeleton-guided anchors and the SMPL solver."""
