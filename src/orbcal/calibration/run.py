"""Run the calibration methods on a dataset and assemble ``calibration.json``.

The method registry :data:`METHODS` maps a name to ``fn(Dataset, **settings) ->
CalibrationResult``: one result per method. Names (the contract's): ``batch`` (the joint
maximum-likelihood estimate, the default), ``paper`` (the seed paper's methods in its
order; its sub-steps ``observer``, ``accumulated``, ``scale_factor``, ``geometric`` are in
the result's ``steps``, not entries of their own), ``ekf`` (the calibration Kalman filter:
its estimate at the end of the data).

Adding a method is one line, and ``orbcal calibrate``, ``calibration.json`` (``per_method``),
the terminal table and the report pick it up::

    from orbcal.calibration.run import METHODS
    METHODS["mine"] = lambda ds, **settings: CalibrationResult("mine", b, M, cov, ds.C_GS)

A function that returns ``{name: CalibrationResult, ...}`` (the older form) is accepted:
``result[name]`` is the method's result and any other entries become its ``steps``.
"""

from collections.abc import Callable, Mapping

import numpy as np

from orbcal.calibration.result import CalibrationResult
from orbcal.errors import OrbcalInputError
from orbcal.telemetry.dataset import Dataset

__all__ = ["METHODS", "available_methods", "run_method", "run_methods", "as_result", "data_block",
           "crlb_block", "unusable_reason", "MOST_REJECTED", "NotApplicable", "method_settings"]

MOST_REJECTED = 0.5  # a method that rejects more than this fraction of the star samples has no result


class NotApplicable(OrbcalInputError):
    """A method that cannot calibrate this kind of dataset (e.g. the EKF of a unit with a
    misalignment process noise): an error when it is the headline, left out with a warning on
    the headline when compared."""


def _plain(ds, estimate_latency=False):
    from orbcal.calibration.joint.unit import is_plain_triad

    return is_plain_triad(ds, bool(estimate_latency))


def _batch(ds: Dataset, **settings) -> CalibrationResult:
    from orbcal.calibration.joint.batch import calibrate_batch

    return calibrate_batch(ds, **settings)


def _paper(ds: Dataset, **settings) -> CalibrationResult:
    from orbcal.calibration.paper.pipeline import calibrate_paper

    latency = settings.pop("estimate_latency", False)
    notes = ["paper: the latency is not estimated (the batch estimates it)"] if latency else []
    if not _plain(ds):
        from orbcal.calibration.paper.combined import least_squares_triad

        ds, note = least_squares_triad(ds)
        notes.insert(0, note)
    result = calibrate_paper(ds, **settings)
    result.warnings = notes + list(result.warnings)
    return result


def _ekf(ds: Dataset, **settings) -> CalibrationResult:
    """The calibration EKF: the triad's (:mod:`~orbcal.calibration.joint.ekf`) for a plain triad,
    the unit's (:mod:`~orbcal.calibration.joint.unit_ekf`) for N gyros, missing channels, several
    heads or with ``estimate_latency``."""
    latency = bool(settings.pop("estimate_latency", False))
    if _plain(ds, latency):
        from orbcal.calibration.joint.ekf import calibrate_ekf

        return as_result("ekf", calibrate_ekf(ds, **settings))
    from orbcal.calibration.joint.unit_ekf import calibrate_unit_ekf

    if np.any(np.asarray(settings.get("misalignment_process_noise", 0.0), float) != 0.0):
        raise NotApplicable("ekf: misalignment_process_noise (a varying M) is tracked by the triad EKF only; this "
                            f"dataset has {ds.n_gyros} gyro channels, {len(ds.star.heads)} head(s), missing channels "
                            "or the latency estimated")
    return as_result("ekf", calibrate_unit_ekf(ds, estimate_latency=latency, **settings))


METHODS: dict[str, Callable[..., CalibrationResult]] = {"batch": _batch, "paper": _paper, "ekf": _ekf}


def available_methods() -> list[str]:
    """Method names that this installation can run, the default first (registry order)."""
    out = []
    for name in METHODS:
        try:
            if name == "paper":
                import orbcal.calibration.paper.pipeline  # noqa: F401
            out.append(name)
        except ImportError:
            continue
    return out


def as_result(name: str, out) -> CalibrationResult:
    """A method function's return value as one :class:`CalibrationResult`.

    ``out`` is a result, or a mapping with the entry ``name`` (the other entries become
    its ``steps``, after any it has).
    """
    if isinstance(out, CalibrationResult):
        return out
    if isinstance(out, Mapping) and isinstance(out.get(name), CalibrationResult):
        result = out[name]
        extra = {k: v for k, v in out.items() if k != name and isinstance(v, CalibrationResult)}
        if extra:
            result.steps = {**result.steps, **extra}
        return result
    raise TypeError(f"calibration method {name!r} returned {type(out).__name__}, expected a CalibrationResult")


def run_method(ds: Dataset, name: str, **settings) -> CalibrationResult:
    """``METHODS[name](ds, **settings)`` as one result, with its ``data`` block set.

    Raises
    ------
    orbcal.errors.OrbcalInputError
        For a name that is not registered.
    """
    if name not in METHODS:
        raise OrbcalInputError(f"method: expected one of {', '.join(METHODS)}, got {name!r}")
    result = as_result(name, METHODS[name](ds, **settings))
    if result.data is None:
        result.data = data_block(ds, result)
    return result


def run_methods(ds: Dataset, methods, progress=None, settings: Mapping | None = None) -> dict[str, CalibrationResult]:
    """``{name: result}`` for each method in ``methods``, in that order (one entry a method;
    sub-steps are in each result's ``steps``). ``settings`` maps a method name to its
    keyword settings; ``progress(name)`` is called before each method."""
    results, skipped = {}, []
    for i, name in enumerate(methods):
        if progress:
            progress(name)
        try:
            results[name] = run_method(ds, name, **dict((settings or {}).get(name, {})))
        except NotApplicable as e:
            if i == 0:
                raise
            skipped.append(f"not run: {e}")
    if skipped and results:
        first = next(iter(results.values()))
        first.warnings = list(first.warnings) + skipped
    return results


def method_settings(estimate_latency: bool = False) -> dict:
    """The per-method settings of ``orbcal calibrate``'s options: ``--estimate-latency`` is
    ``estimate_latency=True`` for every method (the batch and the EKF estimate τ; the paper's
    methods say they do not)."""
    if not estimate_latency:
        return {}
    return {name: {"estimate_latency": True} for name in ("batch", "paper", "ekf") if name in METHODS}


def data_block(ds: Dataset, headline: CalibrationResult) -> dict:
    """The contract's ``data`` block: the reader's rejections plus the estimator's outliers."""
    d = ds.data_summary()
    d["rejected_star_samples"] += int(headline.diagnostics.get("rejected_star_samples", 0))
    return d


def crlb_block(ds: Dataset, headline: CalibrationResult) -> dict | None:
    """The Cramér-Rao bound of the gyro parameters along the estimated rates, for the file (a unit
    that is no plain triad: :func:`~orbcal.calibration.joint.unit_bound.unit_bound_for_result`,
    with ``star_latency_s_sigma`` when the latency was estimated)."""
    from orbcal.calibration.joint.crlb import crlb_for_dataset

    extra = {}
    if headline.n_gyros != ds.n_gyros:  # the paper's virtual triad of a unit: no bound of its own
        return None
    try:
        if headline.triad and _plain(ds):
            sb, sM, _ = crlb_for_dataset(ds, headline)
        else:
            from orbcal.calibration.joint.unit_bound import unit_bound_for_result

            bound = unit_bound_for_result(ds, headline)
            N = headline.n_gyros
            sb, sM = bound.sigma[:N], bound.sigma[N:4 * N].reshape(N, 3)
            if "tau" in bound.names:
                tau = bound.sigma_of("tau")
                extra["star_latency_s_sigma"] = tau if np.isfinite(tau) else None
    except (ValueError, np.linalg.LinAlgError):
        return None

    def finite_or_none(a):
        a = np.asarray(a, float)
        return [finite_or_none(x) for x in a] if a.ndim else (float(a) if np.isfinite(a) else None)

    return {"gyro_bias_sigma": finite_or_none(sb), "gyro_matrix_sigma": finite_or_none(sM), **extra,
            "note": "Cramér-Rao bound along the estimated rates, with the stated (or estimated) noise; "
                    "null where the data cannot determine the parameter at all"}


def unusable_reason(result: CalibrationResult, ds: Dataset) -> str | None:
    """Why ``result`` must not be written as a calibration, or None.

    An estimate that did not converge, or that rejected most star samples as outliers
    (more than :data:`MOST_REJECTED` of those the reader kept), is no result: the data
    contradict the model (wrong conventions, a broken sensor), and its σ would be a lie.
    """
    d = result.diagnostics
    if d.get("converged") is False:
        steps = d.get("steps_sigma") or []
        last = f" (last step {steps[-1]:.2g} σ)" if steps else ""
        return f"{result.method}: the estimate did not converge in {d.get('iterations', len(steps))} iterations{last}"
    n_star = len(ds.star.t)
    n_rej = int(d.get("rejected_star_samples", 0))
    if n_star and n_rej > MOST_REJECTED * n_star:
        return (f"{result.method}: {n_rej} of {n_star} star samples rejected as outliers: the gyro and the star "
                "tracker disagree (check units, axes and quaternion conventions)")
    return None
