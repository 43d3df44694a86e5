"""Readers of recordings. The estimator reads only through these, never ground truth by default."""

from .rosbag import Recording, TopicInfo

__all__ = ["Recording", "TopicInfo"]
