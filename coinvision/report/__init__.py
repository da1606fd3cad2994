"""Report: summary.json, frames.csv, figures and report.html for one toss; p(psi) tables."""
