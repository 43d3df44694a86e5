"""Readers of recordings. The estimator reads only through these, never ground truth by default.
`open(path)` says what a path holds (a Dataset); the modes map it."""

from .formats import Dataset, Kind
from .formats import open_dataset as open
from .rosbag import Recording, TopicInfo

__all__ = ["Dataset", "Kind", "Recording", "TopicInfo", "open"]
