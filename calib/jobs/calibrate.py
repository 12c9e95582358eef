"""``calibrate``: logs -> estimates -> measurements -> parameter file -> validation.

The library function behind ``calib calibrate`` (and the scheduled job): it
reads the logs, runs the estimator on the fit part of each motion log
(:func:`calib.validation.data_gate.split_runs`: the last 30 % of each segment
is held out; a test log without a user is fitted whole), takes backlash and
end-float from the test logs if given, builds the candidate parameter file
(only identified parameters change), gates it on the held-out part (the data
gate: does its plant explain the logged torques, better than the current
file's?), validates it in closed loop against the current file, and writes it
atomically only if both passed (or ``force``). An existing file at ``out`` is
kept as a numbered copy before it is replaced.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from calib import __version__
from calib.atomic import atomic_output, next_numbered, numbered_copy
from calib.estimators.api import JOB_ESTIMATOR, estimate
from calib.estimators.parameters import prior_std
from calib.estimators.result import Estimate
from calib.io._files import log_sha256
from calib.io.errors import LogError
from calib.io.load import load_runs
from calib.io.mapping import Mapping, load_mapping
from calib.io.run import Run
from calib.model.covariance import pack
from calib.model.params import ParameterFile, dump_params, load_params
from calib.validation.closed_loop import ValidationResult, validate, with_gate
from calib.validation.data_gate import data_gate, has_user, split_runs

#: channels every motion log must have for friction calibration (docs/data.md)
MOTION_CHANNELS = ("theta", "tau_u", "tau_m_alpha")

#: relative change below which an identified value is "the same" (not in ``updated``)
SAME = 1e-9

Progress = Callable[[str, int, int], None]


class CalibrationInputError(ValueError):
    """Bad input to calibrate (a log, the parameter file, a measurement log). One line."""


@dataclass
class CalibrationResult:
    """Everything ``calibrate`` decided; ``as_dict`` is the CLI's ``--json`` object."""

    candidate: ParameterFile
    current: ParameterFile
    updated: list[str]
    std: dict[str, float]
    reasons: dict[str, str]
    estimates: Estimate  # read as a mapping it is the dict form (``Estimate.as_dict``)
    measurements: dict[str, Any]
    validation: ValidationResult | None
    out: Path | None  # where the file was written (None: not written)
    previous_copy: Path | None = None
    #: proposed | validated | written | forced | validation_failed | nothing_identified
    status: str = "written"
    message: str = ""
    logs: list[str] = field(default_factory=list)
    identified: list[str] = field(default_factory=list)
    #: what its report draws (calib.record.CalibrationRecord), when asked for (keep_record)
    record: Any = None

    @property
    def passed(self) -> bool:
        return self.validation is not None and self.validation.passed

    def as_dict(self) -> dict[str, Any]:
        v = self.validation
        return {
            "params": self.candidate.plant.as_dict(),
            "std": self.std,
            "updated": self.updated,
            "not_identified": self.reasons,
            "validation": None
            if v is None
            else {
                **v.summary(),
                "old_violations": v.old_violations,
                "per_input": v.per_input,
            },
            "measurements": self.measurements,
            "out": None if self.out is None else str(self.out),
            "previous_copy": None if self.previous_copy is None else str(self.previous_copy),
            "status": self.status,
            "message": self.message,
            "logs": self.logs,
        }


def _read_one(path: Path, mapping: Mapping) -> Run:
    loaded = load_runs([path], mapping)
    if loaded.skipped:
        raise CalibrationInputError(str(loaded.skipped[0]))
    return loaded.runs[0]


def measure(backlash_log: Path | None, static_log: Path | None, mapping: Mapping,
            current: ParameterFile, lever_m: float | None = None) -> dict[str, Any]:  # fmt: skip
    """Backlash and end-float/flexibility from test logs (calib.measure), as dicts."""
    out: dict[str, Any] = {}
    if backlash_log is not None:
        from calib.measure.backlash import measure_backlash

        run = _read_one(backlash_log, mapping)
        try:
            out["backlash"] = measure_backlash(run, current.plant).as_dict()
        except LogError as exc:
            raise CalibrationInputError(str(exc)) from None
        out["backlash"]["log"] = str(backlash_log)
    if static_log is not None:
        from calib.measure.static import measure_static

        run = _read_one(static_log, mapping)
        lever = lever_m if lever_m is not None else float(run.metadata.get("lever_m", 0.4))
        try:
            out["static"] = measure_static(run, lever).as_dict()
        except LogError as exc:
            raise CalibrationInputError(str(exc)) from None
        out["static"]["log"] = str(static_log)
    return out


def _measured_values(measurements: dict[str, Any]) -> tuple[dict[str, float], dict[str, float]]:
    values, std = {}, {}
    if "backlash" in measurements:
        values["backlash"] = float(measurements["backlash"]["backlash"])
        std["backlash"] = float(measurements["backlash"]["backlash_std"])
    if "static" in measurements:
        s = measurements["static"]
        for key in ("end_float_compliance", "link_compliance"):
            values[key] = float(s[key])
            if f"{key}_std" in s:
                std[key] = float(s[f"{key}_std"])
    return values, std


def _stribeck_consistency(current: ParameterFile, values: dict[str, float],
                          identified: dict[str, bool]) -> dict[str, float]:  # fmt: skip
    """mu_s for worms whose mu_d was identified and mu_s was not: the ratio is kept.

    The Stribeck excess is not seen in closed-loop logs (docs/estimators.md), but
    ``mu_s < mu_d`` is not physical, and leaving mu_s behind on every update would
    erode the Stribeck excess toward zero (measured in the five-day test: the ratio
    went from 1.2 to 1.01). The assumption is that drift (temperature, wear) scales
    the friction curve; the file's ``not_identified`` reason says so.
    """
    out = {}
    for worm in ("alpha", "beta"):
        s, d = f"mu_s_{worm}", f"mu_d_{worm}"
        if identified.get(s) or d not in values:
            continue
        ratio = getattr(current.plant, s) / getattr(current.plant, d)
        out[s] = float(values[d] * max(ratio, 1.0))
    return out


def propose(runs: Sequence[Run], paths: Sequence[Path], current: ParameterFile,
            estimator: str = JOB_ESTIMATOR, measurements: dict[str, Any] | None = None,
            ) -> CalibrationResult:  # fmt: skip
    """Estimate from ``runs`` and build the candidate plant (not validated, not written).

    ``status`` is ``nothing_identified`` (with the reasons in ``message``) when the
    logs identified nothing and no measurement was given, else ``proposed``.
    """
    measurements = measurements or {}
    for run, path in zip(runs, paths, strict=True):
        missing = [c for c in MOTION_CHANNELS if c not in run.data]
        if missing:
            raise CalibrationInputError(
                f"{path}: {missing[0]}: missing channel (friction calibration needs "
                f"{', '.join(MOTION_CHANNELS)}; missing {', '.join(missing)})"
            )
    fit_runs, _ = split_runs(runs)  # the held-out part is the data gate's (validate_proposal)
    try:
        std0 = prior_std(current)
        est = estimate(fit_runs, current.plant, estimator, std0)
    except ValueError as exc:
        raise CalibrationInputError(f"{paths[0]}: {exc}") from None
    identified = [n for n, ok in est.identified.items() if ok]
    values = {n: float(est.params[n]) for n in identified}
    std = {n: float(est.std[n]) for n in identified if est.std[n] is not None}
    derived = _stribeck_consistency(current, values, est.identified)
    values.update(derived)
    mvalues, mstd = _measured_values(measurements)
    values.update(mvalues)
    std.update(mstd)
    plant = current.plant.with_values(**values)
    updated = [n for n, v in values.items()
               if abs(v - getattr(current.plant, n)) > SAME * max(abs(v), 1e-30)]  # fmt: skip
    reasons = {n: r for n, r in est.reasons.items() if not est.identified.get(n)}
    for n in derived:
        reasons[n] = (f"{reasons.get(n, 'not identified')}; scaled with the new mu_d at the "
                      "file's mu_s/mu_d ratio (the Stribeck shape is kept)")  # fmt: skip
    result = CalibrationResult(
        candidate=dataclasses.replace(current, plant=plant), current=current, updated=updated,
        std=std, reasons=reasons, estimates=est, measurements=measurements, validation=None,
        out=None, logs=[str(p) for p in paths], status="proposed",
    )  # fmt: skip
    result.identified = identified
    if not identified and not mvalues:
        result.status = "nothing_identified"
        why = "; ".join(f"{n}: {r}" for n, r in reasons.items())
        result.message = f"no parameter could be identified from the logs, nothing changed ({why})"
    return result


def validate_proposal(result: CalibrationResult, runs: Sequence[Run], paths: Sequence[Path],
                      params_path: str | Path, draws: int = 20, seed: int = 0,
                      progress: Progress | None = None,
                      now: datetime | None = None) -> CalibrationResult:  # fmt: skip
    """Gate the candidate on the held-out data and validate it in closed loop.

    ``runs`` are the whole logs (as given to :func:`propose`, which fitted their
    fit parts). Returns a new result: the candidate with its ``calibration``
    section, the validation and the status; ``result`` is left as it was.
    """
    est, current, plant = result.estimates, result.current, result.candidate.plant
    cov = None if est.cov is None else np.array(est.cov)  # a writeable copy for validation
    if progress is not None:
        progress("validating", 0, 1)
    names = list(est.cov_names)
    # the parameters not identified are drawn with the prior std the estimator reports
    # (``frozen_std``); without it they stay at the file's value. The fallback
    # ``prior_std(current)`` (20 %, 50 % for epsilon) is not applied here: with it a
    # closed-loop log alone never validates (measured on worn-excite.mcap: a draw with
    # mu_s_beta +25 % and J_theta +21 % tracks to 1.58e-3 rad > 1.5e-3), a change of
    # what the tool accepts that is the estimator's to make with its frozen_std
    frozen = est.frozen_std
    v = validate(
        result.candidate, plant, cov, names, logs=runs, current=current,
        draws=draws, seed=seed, frozen_std=frozen, around_current=True,
        progress=None if progress is None else (lambda d, t: progress("validating", d, t)),
    )  # fmt: skip
    # the data gate on the part of each motion log the estimate was not fitted on
    held = split_runs(runs)[1]
    skipped = [str(p) for r, p in zip(runs, paths, strict=True) if not has_user(r)]
    gate = data_gate(plant, held, current.plant, fitted_on_logs=True, not_gated=skipped,
                     cov=cov, cov_names=names)  # fmt: skip
    v = with_gate(v, gate)
    stamp = (now or datetime.now(UTC)).astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    calibration = {
        "created": stamp,
        "tool_version": __version__,
        "estimator": est.estimator,
        "logs": [str(p) for p in paths],
        "logs_sha256": [log_sha256(p) for p in paths],
        "previous_params": str(params_path),
        "std": result.std,
        "updated": result.updated,
        "not_identified": result.reasons,
        "validation": v.summary(max_violations=20),
    }
    if not calibration["updated"]:  # docs/data.md's ROS 2 rules: no empty sequence
        del calibration["updated"]
    kept = [n for n in names if n in result.std]  # the identified values the file holds
    if cov is not None and kept:
        ix = [names.index(n) for n in kept]
        calibration["covariance"] = pack(cov[np.ix_(ix, ix)], kept)
    for kind, m in result.measurements.items():
        calibration[f"{kind}_log"] = m["log"]
        calibration[f"{kind}_log_sha256"] = log_sha256(m["log"])
    return dataclasses.replace(
        result, candidate=dataclasses.replace(result.candidate, calibration=calibration),
        validation=v, status="validated" if v.passed else "validation_failed",
    )  # fmt: skip


def write_proposal(result: CalibrationResult, out: str | Path, force: bool = False,
                   keep_previous: bool = True) -> CalibrationResult:  # fmt: skip
    """Write a validated candidate atomically (an existing ``out`` kept as a numbered copy).

    Nothing is written when validation failed, unless ``force``. Returns a new
    result (where it was written, the numbered copy, the status); ``result`` is left
    as it was.
    """
    out = Path(out)
    v = result.validation
    if v is None:
        raise ValueError("validate the proposal before writing it")
    if not v.passed and not force:
        return dataclasses.replace(
            result, status="validation_failed",
            message=f"validation failed, {out} not written: {v.violations[0]}",
        )  # fmt: skip
    previous = out.read_bytes() if keep_previous and out.exists() else None
    candidate = result.candidate
    copy = next_numbered(out) if previous is not None else None
    if copy is not None and Path(str(candidate.calibration.get("previous_params", ""))) == out:
        # the file replaces itself (the scheduled job): point at where the old one goes
        cal = {**candidate.calibration, "previous_params": str(copy)}
        candidate = dataclasses.replace(candidate, calibration=cal)
    with atomic_output(out) as tmp:
        tmp.write_text(dump_params(candidate), encoding="utf-8")
        # a file that the controller (or the next run) cannot read back never lands
        load_params(tmp, node=None)
    kept = numbered_copy(out, previous, copy) if previous is not None else None  # once in place
    return dataclasses.replace(
        result, candidate=candidate, out=out, previous_copy=kept,
        status="written" if v.passed else "forced",
        message=f"wrote {out}" + ("" if v.passed else " (validation FAILED, --force)"),
    )  # fmt: skip


def load_current(params: str | Path, mapping: str | Path | Mapping | None,
                 node: str | None = None) -> tuple[ParameterFile, Mapping]:  # fmt: skip
    """The current parameter file (its ``node``, else its single node) and the mapping.

    Raises CalibrationInputError.
    """
    from calib.model.params import ParameterFileError

    try:
        current = load_params(params, node=node)
    except ParameterFileError as exc:
        raise CalibrationInputError(str(exc)) from None
    try:
        mp = mapping if isinstance(mapping, Mapping) else load_mapping(mapping)
    except LogError as exc:
        raise CalibrationInputError(str(exc)) from None
    return current, mp


def calibrate(logs: Sequence[str | Path], out: str | Path,
              params: str | Path, mapping: str | Path | Mapping | None = None,
              estimator: str = JOB_ESTIMATOR, backlash_log: str | Path | None = None,
              static_log: str | Path | None = None, draws: int = 20, seed: int = 0,
              force: bool = False, progress: Progress | None = None,
              now: datetime | None = None, node: str | None = None,
              keep_record: bool = False) -> CalibrationResult:  # fmt: skip
    """Calibrate from ``logs`` starting at the parameter file ``params``; write ``out``.

    ``keep_record``: also make the calibration record its report draws (``record``).

    ``node``: the node of ``params`` to read (by name, in any namespace; needed when
    the file holds several) and the key ``out`` is written under; default: the
    file's single node.

    Raises:
        CalibrationInputError: a bad log, parameter file or test log (nothing is
            written and an existing ``out`` is untouched).
    """

    def step(name: str, done: int = 0, total: int = 1) -> None:
        if progress is not None:
            progress(name, done, total)

    current, mp = load_current(params, mapping, node)
    step("reading logs")
    paths = [Path(p) for p in logs]
    loaded = load_runs(paths, mp)
    if loaded.skipped:
        raise CalibrationInputError(str(loaded.skipped[0]))
    if not loaded.runs:
        raise CalibrationInputError("no logs given")
    runs = loaded.runs
    measurements = measure(
        Path(backlash_log) if backlash_log else None,
        Path(static_log) if static_log else None,
        mp,
        current,
    )
    step("estimating")
    result = propose(runs, paths, current, estimator, measurements)
    if result.status != "nothing_identified":
        result = validate_proposal(result, runs, paths, params, draws, seed, progress, now)
        result = write_proposal(result, out, force)
    if keep_record:
        from calib.evidence import record_of_calibration

        step("recording the evidence")
        result = dataclasses.replace(result, record=record_of_calibration(result, runs, mp))
    return result
