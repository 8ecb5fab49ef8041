"""Synthetic drone flights with ground truth, detection synthesis and evaluation metrics."""
