"""Demonstration data: robomimic-format datasets, collection and validation."""
