"""dualworm-calib: recalibration of a dual-worm robotic joint's controller parameters."""

import os

# The fits are small dense problems (12 000 x 10): BLAS threads only contend, and on
# a loaded 2-core machine they slowed the LS fit from 2 s to 20-50 s
# (benchmarks/RESULTS.md). Set before numpy loads; a caller's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
