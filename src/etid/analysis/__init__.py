"""Analyses beyond one fit: the air source from the fixed-volume fills, the flow-sensor gain."""
