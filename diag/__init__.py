"""Unbalance diagnosis (thesis ch. 5): model-based estimation, robust weighting and localisation."""
