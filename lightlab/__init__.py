"""lightlab: physically-based BOP datasets and illumination stress tests for 6D pose estimation."""

__version__ = "0.1.0"
