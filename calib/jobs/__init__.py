"""Jobs built from the pipeline: calibrate (one batch of logs), recalibrate (a folder)."""
