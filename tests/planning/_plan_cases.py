"""Scenarios shared by the planning tests: the paper's spacecraft with sensor or wheel overrides."""

from orbcal.scenario import build_params, load_scenario, scenario_from_dict


def paper_dict():
    return load_scenario("paper").model_dump(exclude_unset=True, exclude_none=True)


def paper_variant(**sections):
    """The paper scenario with ``section={key: value}`` overrides (merged one level deep)."""
    d = paper_dict()
    for sec, kv in sections.items():
        d.setdefault(sec, {}).update(kv)
    sc = scenario_from_dict(d, "test variant")
    return sc, build_params(sc)


def worked_bound_sensors(max_rate_deg_s=5.0):
    """The sensors of references.md's worked bound: MEMS ARW 0.15 °/√h, star tracker 5″ cross and
    35″ about the boresight at 5 Hz; no bias instability (the worked bound has ARW only)."""
    return paper_variant(
        gyro={"bias_instability_deg_per_h": 0.0, "rrw_deg_per_h_per_sqrt_h": 0.0},
        star_tracker={"noise_cross_arcsec": 5.0, "noise_boresight_arcsec": 35.0, "rate_hz": 5.0,
                      "max_rate_deg_s": max_rate_deg_s},
    )
