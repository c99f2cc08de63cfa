"""Baseline controllers of the paper: disturbance observer, Reference and DOBC."""
