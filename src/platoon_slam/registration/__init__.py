"""Scan registration: robust 2D ICP on horizontal slices (paper Sec. 3.3)."""
