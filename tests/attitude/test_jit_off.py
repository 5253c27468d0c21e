"""The kernels give the same numbers compiled and as plain Python (``NUMBA_DISABLE_JIT=1``).

The same driver source runs here, on the jitted kernels, and in a subprocess with the
JIT off; it prints its results as JSON (floats by ``repr``, so exactly). Inputs are fixed
(seeded) and include the small-angle branches, 180° and sign flips.
"""

import json
import math
import os
import subprocess
import sys

import numba
import numpy as np
import pytest

from orbcal.attitude import kernels

TOL = 1e-15  # quaternion components; rad for rotation vectors

DRIVER = '''
import json
import numba
import numpy as np
from orbcal.attitude import kernels as K


def run(inputs):
    """Call every kernel on the inputs; return plain lists (JSON-ready)."""
    Q = [np.array(q, dtype=float) for q in inputs["q"]]
    V = [np.array(v, dtype=float) for v in inputs["v"]]
    PHI = [np.array(p, dtype=float) for p in inputs["phi"]]
    RAW = [np.array(q, dtype=float) for q in inputs["q_raw"]]
    out = {name: [] for name in K.__all__}
    for i, q in enumerate(Q):
        r = Q[(i + 1) % len(Q)]
        o4, o3, C = np.empty(4), np.empty(3), np.empty((3, 3))
        K.qmul_into(q, r, o4)
        out["qmul_into"].append(o4.tolist())
        K.qconj_into(q, o4)
        out["qconj_into"].append(o4.tolist())
        K.rotate_into(q, V[i], o3)
        out["rotate_into"].append(o3.tolist())
        K.rotate_inv_into(q, V[i], o3)
        out["rotate_inv_into"].append(o3.tolist())
        K.dcm_into(q, C)
        out["dcm_into"].append(C.ravel().tolist())
        K.qlog_into(q, o3)
        out["qlog_into"].append(o3.tolist())
        K.qerror_into(q, r, o3)
        out["qerror_into"].append(o3.tolist())
    for q in RAW:
        q = q.copy()
        K.qnormalize_inplace(q)
        out["qnormalize_inplace"].append(q.tolist())
    for i, phi in enumerate(PHI):
        o4 = np.empty(4)
        K.qexp_into(phi, o4)
        out["qexp_into"].append(o4.tolist())
        q = Q[i % len(Q)].copy()
        K.qpropagate_inplace(q, phi)
        out["qpropagate_inplace"].append(q.tolist())
        C = np.empty((3, 3))
        K.dcm_exp_neg_into(phi, C)
        out["dcm_exp_neg_into"].append(C.ravel().tolist())
        o3 = np.empty(3)
        K.coning_increment_into(phi, V[i % len(V)], 0.1, o3)
        out["coning_increment_into"].append(o3.tolist())
    out["jit"] = [not numba.config.DISABLE_JIT and isinstance(K.qmul_into, numba.core.dispatcher.Dispatcher)]
    return out
'''

MAIN = '''
import sys
print(json.dumps(run(json.loads(sys.stdin.read()))))
'''


def _inputs():
    rng = np.random.default_rng(20240613)
    angles = [0.0, 1e-12, 1e-9, 9.99e-7, 1.001e-6, 1e-3, 0.5, 2.0, math.pi - 1e-9, math.pi]
    axes = rng.normal(size=(len(angles), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    phi = axes * np.array(angles)[:, None]
    q = []
    for i, p in enumerate(phi):  # unit quaternions of either sign, built independently
        a = np.linalg.norm(p)
        u = p / a if a > 0 else np.array([0.0, 0.0, 1.0])
        qi = np.concatenate([[math.cos(a / 2)], math.sin(a / 2) * u])
        q.append(-qi if i % 3 == 1 else qi)
    q.extend(rng.normal(size=(6, 4)) / 2.0)  # general ones, normalised below
    q = [qi / np.linalg.norm(qi) for qi in q]
    return {
        "q": [list(qi) for qi in q],
        "v": rng.normal(size=(len(q), 3)).tolist(),
        "phi": phi.tolist() + rng.normal(size=(4, 3)).tolist(),
        "q_raw": (rng.normal(size=(6, 4)) * [[1e-3], [0.1], [1.0], [3.0], [100.0], [1e4]]).tolist(),
    }


def test_kernels_same_with_jit_off():
    if not isinstance(kernels.qmul_into, numba.core.dispatcher.Dispatcher):
        pytest.skip("this run has the JIT off already: nothing to compare against")
    inputs = _inputs()
    namespace = {}
    exec(DRIVER, namespace)  # noqa: S102 - the driver is this module's own source
    jitted = json.loads(json.dumps(namespace["run"](inputs)))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    proc = subprocess.run(
        [sys.executable, "-c", DRIVER + MAIN], input=json.dumps(inputs), env=env,
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    plain = json.loads(proc.stdout)
    assert jitted.pop("jit") == [True]
    assert plain.pop("jit") == [False]
    assert set(plain) == set(jitted) == set(kernels.__all__)
    for name in kernels.__all__:
        a, b = np.array(jitted[name]), np.array(plain[name])
        assert a.shape == b.shape and a.size > 0, name
        assert np.all(np.isfinite(a)), name
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL, err_msg=name)
