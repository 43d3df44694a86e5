"""File formats, as symmetric read/write pairs where both exist: TUM trajectories, PLY and PCD
point clouds, map_server and OctoMap grids, MCAP recordings, checkpoints, manifests; every file
written through ``atomic``."""
