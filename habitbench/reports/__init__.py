"""Reports of finished runs: the paper's report, the findings map's, figures and videos."""
