"""The other data the back-end maps, beside the platoon (mapper/): one robot's 2D scans with
odometry (single_robot: CARMEN, URG-04LX), stop-and-go 3D scans (stop_and_go: 3DTK) and robots
measuring each other (cooperative: MR.CLAM)."""
