"""Options shared by the scheduled job's commands (``recalibrate``, ``fleet``)."""

from __future__ import annotations

from typing import Annotated

import typer

MinChangeOpt = Annotated[
    float, typer.Option(help="update when a parameter moved by more std than this")
]
TrackingOpt = Annotated[
    float, typer.Option(help="update when logged max |theta_d - theta| exceeds this, rad")
]
#: --estimator (calib.estimators.api.ESTIMATORS)
ESTIMATOR_HELP = (
    "ls, ekf, both, oe or ls+oe (ls with mu_s and epsilon from the output "
    "error where least squares leaves them or has them loosely)"
)
EstimatorOpt = Annotated[str, typer.Option(help=ESTIMATOR_HELP)]
DrawsOpt = Annotated[int, typer.Option(help="validation plants drawn")]
SeedOpt = Annotated[int, typer.Option(help="seed of draws and sensor noise")]
JsonOpt = Annotated[bool, typer.Option("--json", help="one JSON object on stdout")]
