# Noise profile matched to the paper rather than to a real URG-04LX alone: the panel's
# relative-position error is about 2 cm within 2.5 m and 30 degrees (Huang et al., Sec. 4.2).
# The laser keeps the noise fitted to real URG-04LX logs; the extra error comes from the panel
# settling on its mast each time the lead stops (mount_jitter_*). Measured with
# benchmarks/bench_panel_error.py; see docs/benchmarks.md.
panel:
  mount_jitter_m: 0.015
  mount_jitter_deg: 1.0
