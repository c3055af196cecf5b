"""Temporal views of a cache: MapTracker's association rule, for comparison with our track ids."""
