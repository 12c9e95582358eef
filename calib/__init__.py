"""dualworm-calib: recalibration of a dual-worm robotic joint's controller parameters."""

__version__ = "0.1.0"
