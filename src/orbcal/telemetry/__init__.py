"""Telemetry datasets (the contract's folder format): the in-memory record, readers, writers."""

from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream, Truth
from orbcal.telemetry.reader import read_dataset
from orbcal.telemetry.writer import write_dataset

__all__ = ["Dataset", "GyroStream", "SensorSpec", "StarStream", "Truth", "read_dataset", "write_dataset"]
