"""Evaluation: metrics against ground truth and statistics that compare sensors and models."""
