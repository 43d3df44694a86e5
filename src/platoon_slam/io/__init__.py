"""File formats, as symmetric read/write pairs: TUM trajectories, PLY and PCD point clouds."""
