"""Samples, shards and the Lightning datamodule."""

from scgan_zoo.data.datamodule import TrajectoryDataModule
from scgan_zoo.schema import KEYS, SCHEMA_VERSION, SampleConfig

__all__ = ["KEYS", "SCHEMA_VERSION", "SampleConfig", "TrajectoryDataModule"]
