"""Figures: each takes results and data and returns matplotlib figures or axes."""
