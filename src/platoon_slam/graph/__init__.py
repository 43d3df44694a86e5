"""Factor graphs on GTSAM: pose-graph optimisation (and, next, the platoon's fused graph)."""
