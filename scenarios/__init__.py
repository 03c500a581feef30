"""Scenario and vehicle definitions (TOML data files)."""
