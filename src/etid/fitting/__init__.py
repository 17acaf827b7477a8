"""Fitting: problems, starts, multiple shooting, polish, results, batches and joint fits."""
