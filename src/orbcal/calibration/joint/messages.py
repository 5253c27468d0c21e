"""The warnings the joint estimators (batch, EKF) share, worded once."""

from orbcal.calibration.joint.parameters import PARAMETER_NAMES, PRIOR_LIMITED

__all__ = ["weak_parameters", "estimated_noise", "rejected_samples", "reinitialised"]


def weak_parameters(method, weak, prior_sigma_b, prior_sigma_M):
    """A warning naming the parameters marked undetermined (``weak``, (12,) bool, from
    :func:`~orbcal.calibration.joint.parameters.undetermined`), or None."""
    names = [PARAMETER_NAMES[i] for i in range(12) if weak[i]]
    if not names:
        return None
    return (f"{method}: the data hardly determine " + ", ".join(names) + f" (σ above {PRIOR_LIMITED:g} of the "
            f"prior σ: {prior_sigma_b:g} rad/s for b, {prior_sigma_M:g} for M); their values and σ come from the "
            "prior (rotate about every axis to observe M's columns)")


def estimated_noise(method, noise):
    """A warning listing the noise levels estimated from the data (``noise.source``), or None."""
    est = [k for k, v in noise.source.items() if v == "estimated"]
    if not est:
        return None
    vals = {"gyro_arw": noise.arw, "gyro_rrw": noise.rrw, "star_sigma": list(noise.star_sigma)}
    return f"{method}: noise levels estimated from the data (" + ", ".join(
        f"{k}={vals[k]}" for k in est if k in vals) + ")"


def rejected_samples(method, n, detail):
    return f"{method}: {n} star samples rejected as outliers ({detail})" if n else None


def reinitialised(method, n):
    return (f"{method}: the attitude was re-initialised {n} times (long runs of rejected star samples)"
            if n else None)
