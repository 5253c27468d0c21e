"""Telemetry datasets (the contract's folder format): the in-memory record, readers, writers."""

from orbcal.telemetry.dataset import Dataset, GyroStream, SensorSpec, StarStream, Truth

__all__ = ["Dataset", "GyroStream", "SensorSpec", "StarStream", "Truth"]
