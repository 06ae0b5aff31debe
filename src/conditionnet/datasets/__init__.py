"""Datasets in the conditionnet on-disk format: records, writer, reader, split and validator."""

from .format import (
    CONDITION_CLASSES,
    EFFECT,
    FAILURE_KINDS,
    FORMAT_VERSION,
    PRECONDITION,
    UNKNOWN_CONDITION,
    UNSATISFIED,
    CameraInfo,
    DatasetFormatError,
    DatasetInfo,
    EpisodeMeta,
    Segment,
)
from .reader import Dataset
from .split import make_split, read_split, write_split
from .writer import DatasetWriter

__all__ = [
    "CONDITION_CLASSES",
    "EFFECT",
    "FAILURE_KINDS",
    "FORMAT_VERSION",
    "PRECONDITION",
    "UNKNOWN_CONDITION",
    "UNSATISFIED",
    "CameraInfo",
    "Dataset",
    "DatasetFormatError",
    "DatasetInfo",
    "DatasetWriter",
    "EpisodeMeta",
    "Segment",
    "make_split",
    "read_split",
    "write_split",
]
