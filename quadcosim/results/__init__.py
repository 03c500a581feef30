"""A run's results folder: its layout and telemetry, metrics, figures and report."""
