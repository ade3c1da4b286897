"""One formula, several number types: scalar code run again on arrays or compiled, not rewritten.

The core's formulas are written once for plain floats with the ``math`` module (fast for one
state). :func:`rebind_globals` runs that same code with its globals replaced: ``math`` bound to
NumPy gives the element-wise array form (NumPy's ``sqrt``, ``sin``, ... on arrays), compiled
helpers give Numba's kernel (:mod:`orbit_env._vector_numba`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import types


def rebind_globals(function, **replaced):
    """A copy of ``function`` running its own code with the globals named in ``replaced`` swapped.

    E.g. ``rebind_globals(f, math=numpy)`` is ``f`` on arrays when ``f`` uses only arithmetic and
    ``math`` functions that NumPy also has.
    """
    namespace = dict(function.__globals__)
    namespace.update(replaced)
    return types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__)


def njit_chain(namespace: dict, names, *, cache: bool = True) -> dict:
    """Numba-compile the functions ``names`` of a module's ``namespace`` (its ``globals()``).

    Each is compiled from its own code with the functions before it in ``names`` (the ones it
    calls) pointing at their compiled versions; returns the namespace holding the compiled
    functions. "numpy" error model: a division by zero or an overflow gives inf / NaN, which the
    kernels' own checks catch, instead of raising inside the loop. ``cache`` keeps the
    compilation on disk; Numba checks only the defining file for changes, so a kernel that calls
    functions of other modules must not be cached.
    """
    import numba

    compiled = dict(namespace)
    for name in names:
        function = namespace[name]
        clone = types.FunctionType(function.__code__, compiled, name, function.__defaults__)
        compiled[name] = numba.njit(error_model="numpy", cache=cache)(clone)
    return compiled


@contextlib.contextmanager
def numba_cache_keyed_on(*modules):
    """Numba functions made with ``cache=True`` inside this block keep their compiled code in a
    folder named by a hash of ``modules``' source files (and Numba's version).

    Numba checks only the file that defines a cached function for changes; a kernel that calls
    functions of other modules would otherwise keep running their old code after an edit. List
    every module whose code the kernels compile. Without a writable cache folder, nothing is cached.
    """
    import numba

    digest = hashlib.sha256(numba.__version__.encode())
    for module in modules:
        with open(module.__file__, "rb") as handle:
            digest.update(handle.read())
    root = numba.config.CACHE_DIR or os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    before = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = os.path.join(root, "orbit-env-numba", digest.hexdigest()[:20])
    try:
        yield
    finally:
        numba.config.CACHE_DIR = before
