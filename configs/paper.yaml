# Noise profile matched to the paper rather than to a real URG-04LX alone: the panel's
# relative-position error is about 2 cm within 2.5 m and 30 degrees (Huang et al., Sec. 4.2).
# The laser keeps the noise fitted to real URG-04LX logs; the extra error comes from the panel
# swaying on its mast, independently in every scan (sway_*). Measured with
# benchmarks/bench_panel_error.py; see docs/benchmarks.md.
panel:
  sway_m: 0.015
  sway_deg: 1.0
