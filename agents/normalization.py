"""Observation normalization for the batched stack: SB3's VecNormalize in one compiled call a step.

:class:`BatchedVecNormalize` is a :class:`stable_baselines3.common.vec_env.VecNormalize` whose
training step (update the running statistics of the observations and returns, normalize, clip)
runs as one Numba kernel instead of ~40 NumPy calls (~0.2 ms a step at 256 copies, as much as the
batched physics). It reproduces SB3's arithmetic operation by operation, so its statistics and
normalized observations equal VecNormalize's bit for bit (tests/test_normalization.py checks it
against VecNormalize itself): NumPy's float32 mean and variance over the copies (row by row,
in float32), the float64 parallel-variance update of ``RunningMeanStd.update_from_moments``, and
for the (n,) returns NumPy's pairwise summation. Its statistics are saved as plain arrays
(agents.archive.save_statistics), as a VecNormalize's are. Without Numba, or for anything but a Box observation,
it is VecNormalize.
"""

from __future__ import annotations

import inspect
import sys

import numpy as np
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

#: NumPy's pairwise summation works on blocks of this many elements (numpy/_core/src/umath/loops_utils.h).
_PAIRWISE_BLOCK = 128


def _block_sum(a, start, n):
    """NumPy's sum of a block of at most 128 float64 elements ``a[start:start + n]``: in order
    below 8, else eight interleaved partial sums combined pairwise, then the rest in order."""
    if n < 8:
        total = 0.0
        for i in range(n):
            total += a[start + i]
        return total
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[start + i]
        r1 += a[start + i + 1]
        r2 += a[start + i + 2]
        r3 += a[start + i + 3]
        r4 += a[start + i + 4]
        r5 += a[start + i + 5]
        r6 += a[start + i + 6]
        r7 += a[start + i + 7]
        i += 8
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        total += a[start + i]
        i += 1
    return total


def _first_half(n):
    """Where NumPy splits a sum of n > 128 elements: half of n, rounded down to a multiple of 8."""
    half = n // 2
    return half - half % 8


def _pairwise_sum(a, start, n):
    """``np.add.reduce`` of the float64 ``a[start:start + n]``, in NumPy's order.

    NumPy halves the range until blocks of at most 128 (:func:`_block_sum`) and adds the two
    halves' sums; the same tree is walked here with an explicit stack (Numba's on-disk cache does
    not hold recursive functions).
    """
    if n <= _PAIRWISE_BLOCK:
        return _block_sum(a, start, n)
    starts = np.empty(64, dtype=np.int64)
    counts = np.empty(64, dtype=np.int64)
    phase = np.zeros(64, dtype=np.int64)  # 1: its first half is being summed; 2: its second
    first = np.empty(64)
    depth = 0
    starts[0], counts[0] = start, n
    while True:
        if counts[depth] > _PAIRWISE_BLOCK:  # split: sum the first half first
            phase[depth] = 1
            starts[depth + 1], counts[depth + 1] = starts[depth], _first_half(counts[depth])
            depth += 1
            continue
        value = _block_sum(a, starts[depth], counts[depth])
        while True:  # hand the finished sum up
            depth -= 1
            if depth < 0:
                return value
            if phase[depth] == 1:  # now the second half
                first[depth] = value
                phase[depth] = 2
                half = _first_half(counts[depth])
                starts[depth + 1], counts[depth + 1] = starts[depth] + half, counts[depth] - half
                depth += 1
                break
            value = first[depth] + value


def _moments_update(mean, var, count, batch_mean, batch_var_times_count, batch_count):
    """``RunningMeanStd.update_from_moments``'s arithmetic for one entry, float64; the caller
    forms ``batch_var * batch_count`` in the precision NumPy does (float32 for observations)."""
    delta = batch_mean - mean
    total = count + batch_count
    new_mean = mean + delta * batch_count / total
    m_2 = var * count + batch_var_times_count + delta * delta * count * batch_count / (count + batch_count)
    return new_mean, m_2 / (count + batch_count)


def _normalized_rows(obs, mean, var, epsilon, clip_obs, out):
    """``VecNormalize.normalize_obs`` of float32 rows ``obs`` (n, d) into ``out`` (float32):
    (obs - mean) / sqrt(var + epsilon) in float64, clipped to +-clip_obs."""
    scale = np.empty(obs.shape[1])
    for j in range(obs.shape[1]):
        scale[j] = np.sqrt(var[j] + epsilon)
    for i in range(obs.shape[0]):
        for j in range(obs.shape[1]):
            value = (obs[i, j] - mean[j]) / scale[j]
            out[i, j] = min(max(value, -clip_obs), clip_obs)


def _training_step(obs, mean, var, count, returns, rewards, gamma, ret_mean, ret_var, ret_count, epsilon,
                   clip_obs, update_obs, out):
    """One training step of VecNormalize on a Box observation; returns the returns' new statistics.

    Updates ``mean``, ``var`` (the observation statistics, float64 (d,)) and ``returns`` (n,) in
    place (when ``update_obs``: the observation statistics, counted ``count``), writes the
    normalized, clipped observations into ``out`` (float32 (n, d)).
    """
    n, d = returns.shape[0], obs.shape[1]
    if update_obs:
        # np.mean / np.var over axis 0 of float32 rows: each column summed in float32, row after
        # row (the loops run over the columns innermost, in the same order per column).
        nf = np.float32(n)
        total = np.zeros(d, dtype=np.float32)
        for i in range(n):
            for j in range(d):
                total[j] += obs[i, j]
        batch_mean = np.empty(d, dtype=np.float32)
        for j in range(d):
            batch_mean[j] = np.float32(total[j] / nf)
            total[j] = np.float32(0.0)
        for i in range(n):
            for j in range(d):
                deviation = obs[i, j] - batch_mean[j]
                total[j] += deviation * deviation
        for j in range(d):
            batch_var = np.float32(total[j] / nf)
            # batch_var * batch_count: a float32 array times a Python int stays float32 in NumPy.
            mean[j], var[j] = _moments_update(mean[j], var[j], count, np.float64(batch_mean[j]),
                                              np.float64(batch_var * nf), n)
    _normalized_rows(obs, mean, var, epsilon, clip_obs, out)
    for i in range(n):
        returns[i] = returns[i] * gamma + rewards[i]
    batch_mean = _pairwise_sum(returns, 0, n) / n
    squares = np.empty(n)
    for i in range(n):
        squares[i] = (returns[i] - batch_mean) * (returns[i] - batch_mean)
    batch_var = _pairwise_sum(squares, 0, n) / n
    ret_mean, ret_var = _moments_update(ret_mean, ret_var, ret_count, batch_mean, batch_var * n, n)
    return ret_mean, ret_var


_KERNEL = None
_NORMALIZED_ROWS = None


def _kernel():
    """:func:`_training_step` compiled by Numba (once, then from the on-disk cache), or None without
    Numba; :func:`_normalized_rows` compiled is kept in ``_NORMALIZED_ROWS``."""
    global _KERNEL, _NORMALIZED_ROWS
    if _KERNEL is None:
        try:
            from orbit_env.array_forms import njit_chain, numba_cache_keyed_on
        except ImportError:
            _KERNEL = False
        else:
            try:
                import numba  # noqa: F401
            except ImportError:
                _KERNEL = False
            else:
                with numba_cache_keyed_on(sys.modules[__name__]):
                    names = ("_block_sum", "_first_half", "_pairwise_sum", "_moments_update", "_normalized_rows",
                             "_training_step")
                    compiled = njit_chain(globals(), names)
                    _KERNEL, _NORMALIZED_ROWS = compiled["_training_step"], compiled["_normalized_rows"]
    return _KERNEL or None


class BatchedVecNormalize(VecNormalize):
    """VecNormalize with its training step compiled (the same numbers; see the module docstring).

    Takes VecNormalize's arguments. Evaluation (``training=False``), dict observations and a
    machine without Numba run VecNormalize's own step.
    """

    def step_wait(self) -> VecEnvStepReturn:
        kernel = _kernel()
        if kernel is None or not self.training or isinstance(self.obs_rms, dict):
            return super().step_wait()
        obs, rewards, dones, infos = self.venv.step_wait()
        self.old_obs = obs
        self.old_reward = rewards
        n = len(rewards)
        if self.norm_obs:
            observations = np.ascontiguousarray(obs, dtype=np.float32)
            out = np.empty(observations.shape, dtype=np.float32)
        else:
            observations = out = np.empty((n, 0), dtype=np.float32)
        # New statistics arrays, as RunningMeanStd.update makes; the returns are this wrapper's own.
        mean, var = self.obs_rms.mean.copy(), self.obs_rms.var.copy()
        if self.returns.dtype != np.float64 or not self.returns.flags.c_contiguous:
            self.returns = np.ascontiguousarray(self.returns, dtype=np.float64)
        ret = self.ret_rms
        ret_mean, ret_var = kernel(observations, mean, var, float(self.obs_rms.count), self.returns, rewards,
                                   float(self.gamma), float(ret.mean), float(ret.var), float(ret.count),
                                   float(self.epsilon), float(self.clip_obs), self.norm_obs, out)
        if self.norm_obs:
            self.obs_rms.mean, self.obs_rms.var, self.obs_rms.count = mean, var, n + self.obs_rms.count
            obs = out
        ret.mean, ret.var, ret.count = np.float64(ret_mean), np.float64(ret_var), n + ret.count
        rewards = self.normalize_reward(rewards)
        if dones.any():
            finished = [i for i in np.flatnonzero(dones).tolist() if "terminal_observation" in infos[i]]
            if finished:  # element-wise, so one call for all of them gives each its own numbers
                rows = np.array([infos[i]["terminal_observation"] for i in finished])
                if self.norm_obs and rows.dtype == np.float32 and rows.ndim == 2:
                    terminal = np.empty(rows.shape, dtype=np.float32)  # normalize_obs's numbers, compiled
                    _NORMALIZED_ROWS(rows, self.obs_rms.mean, self.obs_rms.var, float(self.epsilon),
                                     float(self.clip_obs), terminal)
                else:
                    terminal = self.normalize_obs(rows)
                for row, index in enumerate(finished):
                    infos[index]["terminal_observation"] = terminal[row]
            self.returns[dones] = 0
        return obs, rewards, dones, infos


def compiled_normalization(statistics: VecNormalize) -> BatchedVecNormalize:
    """A VecNormalize (agents.archive.read_statistics around an environment, to resume a run) as a BatchedVecNormalize
    with the same statistics, settings and wrapped environment."""
    fast = BatchedVecNormalize.__new__(BatchedVecNormalize)
    fast.__dict__.update(statistics.__dict__)
    fast.class_attributes = dict(inspect.getmembers(BatchedVecNormalize))
    return fast
