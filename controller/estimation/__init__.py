"""State estimation from the HIL sensors (attitude filter, per-axis Kalman filters), pure."""
