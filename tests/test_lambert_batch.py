"""The batched Lambert solver: agreement with the scalar one on every branch, and bad input.

Units: km, s, rad, km/s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from orbit_env.constants import MU_EARTH
from lambert_problems import boundary_times, random_problems
from orbit_env.lambert import LambertBatchSolution, LambertError, lambert, lambert_batch

SAMPLE_SIZE = 1800
RADIUS_RANGE = (6500.0, 45000.0)
ANGLE_MARGIN = 0.02  # rad from 0 and pi
#: Agreement with the scalar solver, relative; the two differ by a few ulps of rounding.
AGREEMENT_RTOL = 1e-10


def _sample(n: int, seed: int = 2024):
    """Random problems cycling through (side of pi) x (hyperbolic, lower, upper), either direction, as arrays."""
    problems = random_problems(n, seed, RADIUS_RANGE, ANGLE_MARGIN)
    return tuple(np.array([problem[key] for problem in problems])
                 for key in ("r1", "r2", "tof", "prograde", "expected_branch"))


@pytest.fixture(scope="module")
def sample():
    r1, r2, tof, prograde, expected = _sample(SAMPLE_SIZE)
    scalar = [lambert(r1[i], r2[i], tof[i], prograde=bool(prograde[i])) for i in range(SAMPLE_SIZE)]
    return r1, r2, tof, prograde, expected, scalar


def _relative(batch: np.ndarray, scalar: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.atleast_2d(batch - scalar), axis=-1) / np.linalg.norm(np.atleast_2d(scalar), axis=-1)


def test_batch_agrees_with_the_scalar_solver_on_every_branch(sample):
    r1, r2, tof, prograde, expected, scalar = sample
    batch = lambert_batch(r1, r2, tof, prograde=prograde)
    assert isinstance(batch, LambertBatchSolution) and len(batch) == SAMPLE_SIZE
    # Coverage: every branch on both sides of pi, both directions.
    np.testing.assert_array_equal(batch.branch, expected)
    for branch in ("lower", "upper", "hyperbolic"):
        for beyond_pi in (False, True):
            assert np.sum((batch.branch == branch) & ((batch.transfer_angle > math.pi) == beyond_pi)) >= 100
    assert batch.prograde.any() and not batch.prograde.all()

    v1 = np.array([s.v1 for s in scalar])
    v2 = np.array([s.v2 for s in scalar])
    assert _relative(batch.v1, v1).max() < AGREEMENT_RTOL
    assert _relative(batch.v2, v2).max() < AGREEMENT_RTOL
    for name in ("a", "p", "transfer_angle", "tof"):
        values = np.array([getattr(s, name) for s in scalar])
        np.testing.assert_allclose(getattr(batch, name), values, rtol=AGREEMENT_RTOL, atol=0, err_msg=name)
    for name in ("e", "nu1", "nu2"):
        values = np.array([getattr(s, name) for s in scalar])
        np.testing.assert_allclose(getattr(batch, name), values, rtol=AGREEMENT_RTOL, atol=1e-12, err_msg=name)
    np.testing.assert_array_equal(batch.branch, [s.branch for s in scalar])
    np.testing.assert_array_equal(batch.prograde, [s.prograde for s in scalar])
    # The same Newton path: iteration counts agree except, at most, where rounding tips a step.
    iterations = np.array([s.iterations for s in scalar])
    assert np.mean(batch.iterations == iterations) > 0.99
    assert batch.iterations.max() <= iterations.max() + 1


def test_solution_view_is_a_lambert_solution(sample):
    r1, r2, tof, prograde, _, scalar = sample
    batch = lambert_batch(r1[:5], r2[:5], tof[:5], prograde=prograde[:5])
    single = batch.solution(3)
    assert single.branch == scalar[3].branch and single.prograde == scalar[3].prograde
    np.testing.assert_allclose(single.v1, scalar[3].v1, rtol=AGREEMENT_RTOL)
    assert single.a == pytest.approx(scalar[3].a, rel=AGREEMENT_RTOL)


def test_branch_boundaries_and_the_paper_arc():
    r1 = np.array([7000.0, 0.0])
    rows, tofs = [], []
    for transfer_angle in (1.2, 4.0):
        r2 = 12000.0 * np.array([math.cos(transfer_angle), math.sin(transfer_angle)])
        for boundary in boundary_times(7000.0, 12000.0, transfer_angle):
            for offset in (-1e-9, -1e-14, 0.0, 1e-14, 1e-9):
                rows.append(r2)
                tofs.append(boundary * (1.0 + offset))
    # Table 1 of the paper: 6778 km -> 7378 km over 169 deg.
    rows.append(7378.0 * np.array([math.cos(math.radians(169.0)), math.sin(math.radians(169.0))]))
    tofs.append(math.radians(169.0) / math.sqrt(MU_EARTH / 7078.0**3))
    r1s = np.tile(r1, (len(rows), 1))
    r1s[-1] = (6778.0, 0.0)
    batch = lambert_batch(r1s, np.array(rows), np.array(tofs))
    assert np.isfinite(batch.v1).all() and np.isfinite(batch.v2).all() and np.isfinite(batch.e).all()
    for i in range(len(rows)):
        reference = lambert(r1s[i], rows[i], tofs[i])
        np.testing.assert_allclose(batch.v1[i], reference.v1, rtol=1e-9)
        np.testing.assert_allclose(batch.v2[i], reference.v2, rtol=1e-9)
    assert batch.a[-1] == pytest.approx(7078.0, abs=0.05) and batch.e[-1] == pytest.approx(0.042581, abs=5e-7)


#: Compiled by Numba the solver's elementary functions come from the C library, not CPython's
#: math module: results may differ in the last bits, and a Newton solve by one step.
COMPILED_AGREEMENT_RTOL = 1e-12


def test_the_compiled_rows_are_the_python_solver(sample):
    r1, r2, tof, prograde, _, scalar = sample
    # Numba (the fast extra) is part of the test set-up: "numba" raises without it.
    compiled = lambert_batch(r1[:300], r2[:300], tof[:300], prograde=prograde[:300], backend="numba")
    python = lambert_batch(r1[:300], r2[:300], tof[:300], prograde=prograde[:300], backend="python")
    np.testing.assert_array_equal(lambert_batch(r1[:300], r2[:300], tof[:300], prograde=prograde[:300]).v1, compiled.v1)
    for i in range(300):  # without Numba each row is lambert() of it, bit for bit
        assert np.array_equal(python.v1[i], scalar[i].v1) and python.a[i] == scalar[i].a
    for name in ("v1", "v2", "a", "e", "p", "nu1", "nu2", "transfer_angle"):
        np.testing.assert_allclose(getattr(compiled, name), getattr(python, name), rtol=COMPILED_AGREEMENT_RTOL,
                                   atol=1e-12, err_msg=name)
    assert (compiled.branch == python.branch).all()
    assert np.abs(compiled.iterations - python.iterations).max() <= 1
    # Errors name the caller's indices either way.
    bad = r2[:300].copy()
    bad[200] = r1[200] * 2.0  # collinear with r1
    with pytest.raises(LambertError, match=r"\[200\]"):
        lambert_batch(r1[:300], bad, tof[:300])


def test_one_tof_and_one_direction_broadcast_and_empty_input_works():
    r1 = np.array([[7000.0, 0.0], [0.0, 8000.0]])
    r2 = np.array([[0.0, 9000.0], [-9000.0, 100.0]])
    batch = lambert_batch(r1, r2, 3000.0, prograde=False)
    assert batch.tof.tolist() == [3000.0, 3000.0] and not batch.prograde.any()
    reference = lambert(r1[1], r2[1], 3000.0, prograde=False)
    np.testing.assert_allclose(batch.v1[1], reference.v1, rtol=AGREEMENT_RTOL)
    empty = lambert_batch(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    assert len(empty) == 0 and empty.v1.shape == (0, 2)


GOOD_R1 = np.array([[7000.0, 0.0], [7100.0, 10.0], [6900.0, -50.0]])
GOOD_R2 = np.array([[0.0, 9000.0], [-100.0, 9100.0], [100.0, 8900.0]])
GOOD_TOF = np.array([2500.0, 2600.0, 2700.0])


def _with(array: np.ndarray, index: int, value) -> np.ndarray:
    array = array.copy()
    array[index] = value
    return array


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"r1": GOOD_R1[0]}, "shape"),
        ({"r1": np.zeros((3, 3))}, "shape"),
        ({"r1": "seven"}, "positions"),
        ({"r2": GOOD_R2[:2]}, "as many"),
        ({"r1": _with(GOOD_R1, 1, np.nan)}, r"r1 must be finite.*\[1\]"),
        ({"r2": _with(GOOD_R2, 2, np.inf)}, r"r2 must be finite.*\[2\]"),
        ({"r1": _with(GOOD_R1, 2, 0.0)}, r"focus.*\[2\]"),
        ({"r2": _with(GOOD_R2, 0, (-9000.0, 0.0))}, r"collinear.*\[0\]"),
        ({"r2": _with(GOOD_R2, 1, GOOD_R1[1] * 3.0)}, r"collinear.*\[1\]"),
        ({"tof": _with(GOOD_TOF, 1, 0.0)}, r"tof.*\[1\]"),
        ({"tof": _with(GOOD_TOF, 0, -5.0)}, r"tof.*\[0\]"),
        ({"tof": _with(GOOD_TOF, 2, np.nan)}, r"tof.*\[2\]"),
        ({"tof": GOOD_TOF[:2]}, "tof"),
        ({"mu": 0.0}, "mu"),
        ({"mu": math.inf}, "mu"),
        ({"rtol": 1.0}, "rtol"),
        ({"rtol": -1e-12}, "rtol"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"max_iterations": 2.5}, "max_iterations"),
        ({"prograde": np.array([True, False])}, "prograde"),
        ({"prograde": "yes"}, "prograde"),
        ({"backend": "cuda"}, r"backend must be one of \('auto', 'python', 'numba'\), got 'cuda'"),
        ({"backend": None}, "backend"),
    ],
)
def test_bad_inputs_raise_lambert_errors_naming_the_problems(kwargs, match):
    arguments = {"r1": GOOD_R1, "r2": GOOD_R2, "tof": GOOD_TOF}
    options = {key: kwargs.pop(key) for key in list(kwargs) if key in ("mu", "rtol", "max_iterations", "prograde", "backend")}
    arguments.update(kwargs)
    with pytest.raises(LambertError, match=match):
        lambert_batch(arguments["r1"], arguments["r2"], arguments["tof"], **options)
    assert issubclass(LambertError, ValueError)


def test_no_convergence_names_the_unconverged_problems():
    r1 = np.array([[6778.0, 0.0], [7000.0, 0.0]])
    angle = math.radians(169.0)
    r2 = np.array([[7378.0 * math.cos(angle), 7378.0 * math.sin(angle)], [0.0, 7100.0]])
    tof = np.array([angle / math.sqrt(MU_EARTH / 7078.0**3), 1500.0])
    needed = lambert_batch(r1, r2, tof).iterations
    with pytest.raises(LambertError, match="converge"):
        lambert_batch(r1, r2, tof, max_iterations=int(needed.max()) - 1)
    assert (lambert_batch(r1, r2, tof, max_iterations=int(needed.max())).iterations == needed).all()
