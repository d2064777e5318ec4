"""Evaluation: trajectory and map metrics against ground truth or published references."""
