"""Datasets: the dataset store, and the scan sets written into it."""
