"""Analysis of sweep result files: FIT maps, worst case, certificate, report."""
