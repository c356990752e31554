"""Scenario files: the shipped examples and the validated TOML schema."""

from fomas.scenario.schema import Scenario, load, shipped, shipped_path

__all__ = ["Scenario", "load", "shipped", "shipped_path"]
