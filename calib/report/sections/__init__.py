"""The report's sections after the summary and the parameter table, one module per job.

Every builder takes a :class:`View` of a :class:`~calib.record.CalibrationRecord`
and returns a :class:`~calib.report.model.Section`; without its data the section
is :func:`~calib.report.model.absent` (a one-line note, no plot). No builder
computes evidence: that is calib.evidence's, at calibration time.
"""

from calib.report.inputs import whiteness
from calib.report.sections.ekf import ekf_section
from calib.report.sections.fit import model_fit_section, residual_section
from calib.report.sections.friction import stribeck_section
from calib.report.sections.gate import data_gate_section
from calib.report.sections.history import history_section
from calib.report.sections.tests import backlash_section, static_section
from calib.report.sections.validation import validation_section
from calib.report.sections.view import View

#: section id -> builder, in report order
BUILDERS = (
    ("model-fit", model_fit_section),
    ("residuals", residual_section),
    ("data-gate", data_gate_section),
    ("stribeck", stribeck_section),
    ("ekf", ekf_section),
    ("backlash", backlash_section),
    ("static", static_section),
    ("validation", validation_section),
    ("history", history_section),
)

__all__ = ["BUILDERS", "View", "whiteness"]
