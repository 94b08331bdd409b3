"""Synthetic articulated RGB-D scenes with exact ground truth."""
