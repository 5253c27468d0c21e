"""The kernel's records and its fused RK4: documented fields, state carried between chunks,
and the step equal bit for bit to classical RK4 on the model's own derivative."""

import re

import numpy as np
import pytest

from orbcal.dynamics.rigid_flex import core_inertia_inverse, deriv, rk4_step
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sim import records, simulator
from orbcal.sim.simulator import OnboardCorrection, simulate

RECORDS = [records.Dynamics, records.Guidance, records.Control, records.Onboard, records.GyroModel,
           records.StarModel, records.Outputs, records.LoopState]


@pytest.mark.parametrize("rec", RECORDS, ids=lambda r: r.__name__)
def test_every_field_is_documented_once_with_its_unit(rec):
    """The docstring table names each field exactly once, in the record's order."""
    rows = re.findall(r"^    (\w+) +\(", rec.__doc__, flags=re.M)
    assert rows == list(rec._fields)


def _rk4_from_deriv(y, dt, T, tau, I_B, Ainv, W, delta, K, C, nw, nm):
    """Classical RK4 written plainly on :func:`deriv` (the textbook's four slopes)."""
    k = [np.zeros_like(y) for _ in range(4)]
    deriv(y, T, tau, I_B, Ainv, W, delta, K, C, nw, nm, k[0])
    deriv(y + 0.5 * dt * k[0], T, tau, I_B, Ainv, W, delta, K, C, nw, nm, k[1])
    deriv(y + 0.5 * dt * k[1], T, tau, I_B, Ainv, W, delta, K, C, nw, nm, k[2])
    deriv(y + dt * k[2], T, tau, I_B, Ainv, W, delta, K, C, nw, nm, k[3])
    y = y + dt / 6.0 * (k[0] + 2.0 * k[1] + 2.0 * k[2] + k[3])
    y[0:4] /= np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2] + y[3] * y[3])
    return y


@pytest.mark.parametrize("nw, nm", [(4, 2), (0, 2), (3, 0), (0, 0), (6, 3)])
def test_fused_rk4_equals_rk4_on_deriv_bit_for_bit(nw, nm):
    rng = np.random.default_rng(nw * 10 + nm)
    I_B = np.array([[10.0, 0.3, -0.2], [0.3, 12.0, 0.4], [-0.2, 0.4, 8.0]])
    delta = rng.uniform(-0.6, 0.6, (nm, 3))
    Om = 2 * np.pi * rng.uniform(0.3, 2.0, nm)
    K, C = 2 * 0.01 * Om, Om**2
    W = rng.standard_normal((3, nw))
    W /= np.linalg.norm(W, axis=0) if nw else 1.0
    Ainv = core_inertia_inverse(I_B, delta)
    n = 7 + nw + 2 * nm
    y = rng.standard_normal(n) * 0.05
    y[0:4] = rng.standard_normal(4)
    y[0:4] /= np.linalg.norm(y[0:4])
    bufs = [np.zeros(n) for _ in range(5)]
    for step in range(200):
        T = rng.standard_normal(3) * 1e-3
        tau = rng.standard_normal(nw) * 1e-2
        ref = _rk4_from_deriv(y, 0.01, T, tau, I_B, Ainv, W, delta, K, C, nw, nm)
        rk4_step(y, 0.01, T, tau, I_B, Ainv, W, delta, K, C, nw, nm, *bufs)
        assert np.array_equal(y, ref), step


def _paper_short(paper):
    paper["manoeuvres"] = paper["manoeuvres"][:2]
    paper["simulation"]["duration_s"] = 120.0
    return build_params(scenario_from_dict(paper))


@pytest.mark.parametrize("knowledge", ["truth", "kalman"])
def test_chunks_of_any_length_give_the_numbers_of_one_chunk(paper, monkeypatch, knowledge):
    """The records carry every piece of state between chunks, the held gravity-gradient
    torque included, also when a chunk ends between two gyro samples."""
    p = _paper_short(paper)
    corr = OnboardCorrection(M=p.M0, b=p.b0)
    one = simulate(p, seed=3, knowledge=knowledge, correction=corr)
    monkeypatch.setattr(simulator, "CHUNK_STEPS", 777)  # not a multiple of the 10 steps per gyro sample
    many = simulate(p, seed=3, knowledge=knowledge, correction=corr)
    for f in ("gyro", "q_IS", "star_valid", "q_IB", "omega_B", "bias_G", "q_IB_est", "omega_B_est", "torque_B",
              "h_wheels"):
        assert np.array_equal(getattr(one, f), getattr(many, f)), f
    for key, value in one.extra.items():
        assert np.array_equal(value, many.extra[key]), key


def test_chunks_carry_the_onboard_state_of_a_unit_losing_a_gyro(monkeypatch):
    """The onboard software's own state (live channels, their least squares, the next star row
    to take, the re-acquisition count) carries over a chunk boundary as well."""
    import tomllib
    from importlib import resources

    d = tomllib.loads((resources.files("orbcal.scenario") / "builtin" / "redundant.toml").read_bytes().decode())
    d["manoeuvres"] = d["manoeuvres"][:2]
    d["simulation"]["duration_s"] = 60.0
    d["gyro"]["failure_time_s"] = {2: 30.0}
    p = build_params(scenario_from_dict(d))
    one = simulate(p, seed=3, knowledge="kalman")
    monkeypatch.setattr(simulator, "CHUNK_STEPS", 777)
    many = simulate(p, seed=3, knowledge="kalman")
    for f in ("gyro", "q_IB", "q_IB_est", "omega_B_est", "torque_B"):
        assert np.array_equal(getattr(one, f), getattr(many, f), equal_nan=True), f
    for key, value in one.extra.items():
        assert np.array_equal(value, many.extra[key]), key


def test_records_hold_float64_contiguous_arrays(paper):
    """numba compiles one specialisation for the records the simulator builds."""
    p = _paper_short(paper)
    st, parts, out = simulator.kernel_records(p, simulator.build_segments(simulator.manoeuvre_list(p.scenario),
                                                                          p.q_IB0), OnboardCorrection.raw(p),
                                              records.KNOWLEDGE_SENSORS, simulator._noise(p, 1, 11, 6))
    for rec in (st, *parts, out):
        for name, value in zip(rec._fields, rec, strict=True):
            if isinstance(value, np.ndarray):
                assert value.flags.c_contiguous, (type(rec).__name__, name)
                assert value.dtype in (np.float64, np.int64, np.int8), (type(rec).__name__, name)
            else:
                assert isinstance(value, (float, int, bool)), (type(rec).__name__, name)


def test_wheel_command_held_then_limited_is_the_admissible_allocation():
    """The kernel forms ``−W⁺ T_c`` once per held torque and limits it every step."""
    from orbcal.dynamics.wheels import (
        allocate_into,
        allocation_matrix,
        pyramid_axes,
        wheel_command_into,
        wheel_limit_into,
    )

    rng = np.random.default_rng(4)
    W = pyramid_axes(4, 0.6)
    Wpinv = allocation_matrix(W)
    tau_cmd, tau, tau_ref = np.zeros(4), np.zeros(4), np.zeros(4)
    for _ in range(50):
        T_c = rng.standard_normal(3) * 0.05
        h = rng.uniform(-0.8, 0.8, 4)
        wheel_command_into(T_c, Wpinv, tau_cmd)
        wheel_limit_into(tau_cmd, h, 0.05, 0.6, tau)
        allocate_into(T_c, Wpinv, h, 0.05, 0.6, tau_ref)
        assert np.array_equal(tau, tau_ref)
        oracle = np.clip(-np.linalg.pinv(W) @ T_c, -0.05, 0.05)  # N m
        oracle[((h >= 0.6) & (oracle > 0)) | ((h <= -0.6) & (oracle < 0))] = 0.0
        assert np.allclose(tau, oracle, rtol=0, atol=1e-15)


def test_orbit_position_with_the_plane_given_is_the_orbit_position():
    import math

    from orbcal.dynamics.orbit import orbit_position_unit, orbit_position_unit_cs

    raan, inc, u0, n = 0.7, 1.7034, 0.2, 1.1e-3
    a, b = np.zeros(3), np.zeros(3)
    normal = np.array([math.sin(inc) * math.sin(raan), -math.sin(inc) * math.cos(raan), math.cos(inc)])
    for t in np.linspace(0.0, 6000.0, 13):
        orbit_position_unit(t, u0, n, raan, inc, a)
        orbit_position_unit_cs(t, u0, n, math.cos(raan), math.sin(raan), math.cos(inc), math.sin(inc), b)
        assert np.array_equal(a, b)
        assert abs(np.linalg.norm(b) - 1.0) < 1e-15 and abs(b @ normal) < 1e-15
