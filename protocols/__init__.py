"""Evaluation protocols: how a scan table splits into training, database and query scans."""
