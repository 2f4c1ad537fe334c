"""The benchmark: sections measured against ground truth, plots and the report."""
