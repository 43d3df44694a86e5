"""platoon-slam: lead-follower platoon mapping of lava tubes, caves and mines."""

__version__ = "0.1.0"
