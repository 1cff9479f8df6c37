"""Evaluation: ground truth by distance, exact ranking, and recall metrics."""
