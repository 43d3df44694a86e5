"""Topic and frame names of a platoon recording (documented in docs/recording.md).

Real robots and the simulator use the same names; every name is configurable on the reading
side later, these are the defaults.
"""

GROUND_TRUTH_PREFIX = "/ground_truth/"
PHASE = "/platoon/phase"
TF = "/tf"
TF_STATIC = "/tf_static"
GT_WORLD = "/ground_truth/world"
GT_CENTRELINE = "/ground_truth/centreline"
GT_PLATOON = "/ground_truth/platoon"


def scan(robot: str) -> str:
    return f"/{robot}/scan"


def tilt(robot: str) -> str:
    return f"/{robot}/tilt"


def imu(robot: str) -> str:
    return f"/{robot}/imu"


def odom(robot: str) -> str:
    return f"/{robot}/odom"


def wheels(robot: str) -> str:
    return f"/{robot}/wheels"


def gt_pose(robot: str) -> str:
    return f"{GROUND_TRUTH_PREFIX}{robot}/pose"


def is_ground_truth(topic: str) -> bool:
    return topic.startswith(GROUND_TRUTH_PREFIX)


def robot_names(count: int) -> list[str]:
    """'lead', 'follower' for a pair; 'lead', 'follower1', ... for longer platoons."""
    if count == 2:
        return ["lead", "follower"]
    return ["lead"] + [f"follower{i}" for i in range(1, count)]
