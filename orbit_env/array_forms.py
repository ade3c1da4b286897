"""One formula, several number types: scalar code run again on arrays or compiled, not rewritten.

The core's formulas are written once for plain floats with the ``math`` module (fast for one
state). :func:`rebind_globals` runs that same code with its globals replaced: ``math`` bound to
NumPy gives the element-wise array form (NumPy's ``sqrt``, ``sin``, ... on arrays), compiled
helpers give Numba's kernel (:mod:`orbit_env._vector_numba`).
"""

from __future__ import annotations

import types


def rebind_globals(function, **replaced):
    """A copy of ``function`` running its own code with the globals named in ``replaced`` swapped.

    E.g. ``rebind_globals(f, math=numpy)`` is ``f`` on arrays when ``f`` uses only arithmetic and
    ``math`` functions that NumPy also has.
    """
    namespace = dict(function.__globals__)
    namespace.update(replaced)
    return types.FunctionType(function.__code__, namespace, function.__name__, function.__defaults__)
