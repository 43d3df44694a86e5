"""Maps: the global point cloud (voxel-merged lead scans)."""
