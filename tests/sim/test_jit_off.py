"""The simulator gives the same numbers with the JIT off (the same source as plain Python)."""

import json
import os
import subprocess
import sys

import numpy as np

SCRIPT = """
import json, sys
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sim.simulator import simulate
d = json.loads(sys.argv[1])
r = simulate(build_params(scenario_from_dict(d)), seed=2)
print(json.dumps({"gyro": r.gyro[-3:].tolist(), "q": r.q_IS[-2:].tolist(), "y": r.q_IB[-1].tolist()}))
"""

SC = {"simulation": {"dt_s": 0.01},
      "spacecraft": {"modes": [{"frequency_hz": 0.8, "coupling_sqrt_kg_m": [0.5, 0.1, 0.2]}]},
      "gyro": {"arw_deg_per_sqrt_h": 0.15, "bias_instability_deg_per_h": 0.5, "output": "increment"},
      "star_tracker": {"noise_cross_arcsec": 5.0, "noise_boresight_arcsec": 40.0},
      "manoeuvres": [{"type": "rotate", "axis_B": [0, 1, 0], "angle_deg": 5.0, "rate_deg_s": 1.0,
                      "accel_deg_s2": 0.5, "hold_after_s": 2.0}]}


# the onboard software on a unit that loses a gyro, with two heads and a latency (issue 9)
SCRIPT_UNIT = """
import json, sys, tomllib
from importlib import resources
from orbcal.scenario import build_params, scenario_from_dict
from orbcal.sim.simulator import simulate
d = tomllib.loads((resources.files("orbcal.scenario") / "builtin" / "redundant.toml").read_bytes().decode())
d["manoeuvres"] = [{"type": "rotate", "axis_B": [0, 1, 0], "angle_deg": 5.0, "rate_deg_s": 1.0,
                    "accel_deg_s2": 0.5, "hold_after_s": 2.0}]
d["gyro"]["failure_time_s"] = {2: 4.0}
d["control"]["knowledge"] = sys.argv[1]
r = simulate(build_params(scenario_from_dict(d)), seed=2)
print(json.dumps({"q": r.q_IB_est[-3:].tolist(), "w": r.omega_B_est[-3:].tolist(), "y": r.q_IB[-1].tolist()}))
"""


def _run(disable, script=SCRIPT, arg=None):
    arg = json.dumps(SC) if arg is None else arg
    env = dict(os.environ, NUMBA_DISABLE_JIT="1" if disable else "0")
    out = subprocess.run([sys.executable, "-c", script, arg], capture_output=True, text=True,
                         env=env, check=True)
    return json.loads(out.stdout)


def test_simulation_is_the_same_with_and_without_the_jit():
    a, b = _run(False), _run(True)
    for k in a:
        assert np.allclose(a[k], b[k], rtol=0, atol=1e-13), k


def test_onboard_software_is_the_same_with_and_without_the_jit():
    """``kalman``: the live channels' least squares, the opened bias covariance, each head's
    update, the fused first fix and the latency (``sensors`` runs the same kernels)."""
    a, b = _run(False, SCRIPT_UNIT, "kalman"), _run(True, SCRIPT_UNIT, "kalman")
    for k in a:
        assert np.allclose(a[k], b[k], rtol=0, atol=1e-13), k
