"""The one place numba is imported. ``jit`` compiles with ``cache=True``.

Set ``NUMBA_DISABLE_JIT=1`` to run the same source as plain Python (a test compares).
"""

import numba

jit = numba.njit(cache=True, nogil=True)

__all__ = ["jit", "numba"]
