"""``orbit-env benchmark``: how fast the environment, Lambert, the controllers and PPO run.

One run measures, on the machine it runs on:

* the baseline: a naive environment that integrates each control step with
  ``scipy.integrate.solve_ivp`` (env-steps/s);
* the single environment through ``gym.make``, for every registered id (env-steps/s);
* the batched environment (``orbit_env.vector``) at several N, per backend (and, NumPy, under
  the ``realistic`` perturbations), and its SB3 VecEnv adapter (env-steps/s, counting every
  copy's step);
* Lambert solves/s, scalar and batched;
* one episode of each reference controller that loads (env-steps/s and seconds);
* SB3 PPO (MlpPolicy 64x64) during ``learn()``, on the batched adapter and on a DummyVecEnv of
  8 single environments, with torch.set_num_threads(1) and (2) (env-steps/s); and on train.py's
  stack with ``vec_env: batched`` (N = 256, n_steps 64, batch 4096, 4 epochs, 1 thread), with the
  share of learn()'s time its environment side takes.

Every rate is also given as a ratio to the baseline's env-steps/s (``x_baseline``). Rates are
medians over repeats of time-boxed loops; the machine (cores, CPU model, load average, library
versions) is recorded with them. ``--quick`` shrinks every size so the whole run takes seconds
(for tests; its figures mean little). Heavy imports (torch, SB3, baselines) happen lazily, only
for the sections that need them.

Usage: ``orbit-env benchmark [--json PATH] [--quick] [--seconds S] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.integrate import solve_ivp

import orbit_env
from orbit_env import ENV_IDS, SCENARIOS, ObservationScale, OrbitTransferEnv, Scenario, encode_observation, get_scenario
from orbit_env.constants import R_EARTH
from orbit_env.dynamics import limit_thrust, state_derivative
from orbit_env.cli import check_output_argument, write_results_json

#: Batch sizes of the batched-environment section.
BATCH_SIZES = (1, 64, 1024, 4096)
QUICK_BATCH_SIZES = (1, 16)
#: Problems per batched Lambert solve.
LAMBERT_BATCH = 100_000
QUICK_LAMBERT_BATCH = 2_000


# --------------------------------------------------------------------------------------------
# The baseline: what a straightforward implementation does
# --------------------------------------------------------------------------------------------


class SolveIvpOrbitEnv(gym.Env):
    """The naive baseline: the same task, each control step integrated by ``solve_ivp``.

    RK45 with rtol = atol = 1e-9 on the paper's equations of motion
    (:func:`orbit_env.dynamics.state_derivative`), the thrust held over the step, the same
    observation encoding and fuel reward; it ends at the last control step or on a crash. It
    exists to be timed, not to be learned on.
    """

    def __init__(self, scenario: Scenario | str = "paper-leo") -> None:
        scenario = get_scenario(scenario)
        if not isinstance(scenario, Scenario):
            raise ValueError("the solve_ivp baseline flies one Scenario, not a family")
        self.scenario = scenario
        reference = OrbitTransferEnv(scenario)
        self.observation_space = reference.observation_space
        self.action_space = reference.action_space
        self._scale = ObservationScale.for_scenario(scenario)
        self._times = scenario.step_end_times()
        self._dv_ref = scenario.reference_trajectory.impulsive_delta_v

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._x = np.array(self.scenario.initial_state)
        self._t = 0.0
        self._k = 0
        return self._observation(), {}

    def step(self, action):
        a = np.array(limit_thrust(float(action[0]), float(action[1]), 1.0))
        thrust = a * self.scenario.thrust_limit
        mu = self.scenario.mu
        t_next = self._times[self._k]
        solution = solve_ivp(lambda _, x: state_derivative(x, thrust, mu), (self._t, t_next), self._x,
                             method="RK45", rtol=1e-9, atol=1e-9)
        reward = -float(np.hypot(*thrust)) * (t_next - self._t) / self._dv_ref
        self._x, self._t = solution.y[:, -1], t_next
        self._k += 1
        terminated = self._k >= len(self._times) or not self._x[0] > R_EARTH
        return self._observation(), reward, terminated, False, {}

    def _observation(self) -> np.ndarray:
        return encode_observation(self._x, self.scenario.target_state, self._t, self.scenario.t_f, self._scale)


# --------------------------------------------------------------------------------------------
# Timing helpers
# --------------------------------------------------------------------------------------------


def machine() -> dict[str, Any]:
    """The machine and library versions the figures come from."""
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            for line in cpuinfo:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {"python": platform.python_version(), "numpy": np.__version__, "gymnasium": gym.__version__,
                "orbit_env": orbit_env.__version__}
    for module in ("scipy", "numba", "torch", "stable_baselines3"):
        try:
            versions[module] = __import__(module).__version__
        except ImportError:
            versions[module] = None
    return {
        "cpu_model": model,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "load_average_1min_at_start": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        **versions,
    }


def rate(run: Callable[[], int], seconds: float, repeats: int) -> float:
    """Median over ``repeats`` of items/s, each repeat calling ``run`` (which returns how many
    items it did) until ``seconds`` have passed."""
    rates = []
    for _ in range(repeats):
        done = 0
        start = time.perf_counter()
        while True:
            done += run()
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
        rates.append(done / elapsed)
    return statistics.median(rates)


def single_env_rate(make_env: Callable[[], gym.Env], seconds: float, repeats: int, chunk: int = 200) -> float:
    """Env-steps/s of one environment under random actions in its box, resets included."""
    env = make_env()
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(chunk, 2)).astype(np.float32)

    def run() -> int:
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        return chunk

    result = rate(run, seconds, repeats)
    env.close()
    return result


def batched_rate(env, seconds: float, repeats: int, step: Callable | None = None) -> float:
    """Env-steps/s of a batched environment (copies x steps) under random actions."""
    n = env.num_envs
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, size=(8, n, 2)).astype(np.float32)
    step = step or env.step
    step(actions[0])  # compiles the Numba kernel, if any, outside the timing

    def run() -> int:
        for batch in actions:
            step(batch)
        return len(actions) * n

    return rate(run, seconds, repeats)


def _with_ratio(record: dict[str, Any], key: str, baseline: float) -> dict[str, Any]:
    record["x_baseline"] = record[key] / baseline if record.get(key) else None
    return record


# --------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------


def bench_baseline(scenario_id: str, seconds: float, repeats: int) -> dict[str, Any]:
    steps = single_env_rate(lambda: SolveIvpOrbitEnv(scenario_id), seconds, repeats, chunk=20)
    return {"name": "solve_ivp environment (RK45, rtol=atol=1e-9, one solve per control step)",
            "scenario": scenario_id, "env_steps_per_s": steps}


def bench_single(seconds: float, repeats: int, baseline: float) -> list[dict[str, Any]]:
    return [
        _with_ratio({"env_id": env_id, "env_steps_per_s": single_env_rate(lambda: gym.make(env_id), seconds, repeats)},
                    "env_steps_per_s", baseline)
        for env_id in ENV_IDS.values()
    ]


def bench_batched(scenario_ids, sizes, seconds, repeats, baseline, perturbations: str | None = None) -> list[dict[str, Any]]:
    """Rows per scenario, backend and size; with ``perturbations`` (a preset) the perturbed step,
    which integrates with NumPy whatever the backend, so only that backend is measured."""
    from orbit_env.vector import BatchedOrbitTransferEnv, numba_available

    backends = ["numpy"] + (["numba"] if numba_available() and perturbations is None else [])
    rows = []
    for scenario_id in scenario_ids:
        for backend in backends:
            for n in sizes:
                env = BatchedOrbitTransferEnv(scenario_id, n, backend=backend, perturbations=perturbations)
                env.reset(seed=0)
                rows.append(_with_ratio({"scenario": scenario_id, "backend": backend, "num_envs": n,
                                         "perturbations": perturbations or "none",
                                         "env_steps_per_s": batched_rate(env, seconds, repeats)},
                                        "env_steps_per_s", baseline))
    return rows


def bench_sb3_vec_env(scenario_id, sizes, seconds, repeats, baseline) -> list[dict[str, Any]]:
    try:
        from agents.vec_env import OrbitVecEnv
    except ImportError as error:
        return [{"skipped": f"stable-baselines3 not importable: {error}"}]
    rows = []
    for full_info in (False, True):
        for n in sizes:
            env = OrbitVecEnv(scenario_id, n, full_info=full_info)
            env.seed(0)
            env.reset()
            rows.append(_with_ratio({"scenario": scenario_id, "num_envs": n, "backend": env.env.backend,
                                     "full_info": full_info,
                                     "env_steps_per_s": batched_rate(env, seconds, repeats, step=env.step)},
                                    "env_steps_per_s", baseline))
    return rows


def _lambert_problems(n: int, seed: int = 0):
    """Random planar geometries over all branches: radii 6,600-42,000 km, any transfer angle
    away from 0 and pi, either direction, times of flight 60 s-1 day (log-uniform)."""
    rng = np.random.default_rng(seed)
    radius1, radius2 = rng.uniform(6600.0, 42000.0, (2, n))
    angle1 = rng.uniform(0.0, 2.0 * math.pi, n)
    sweep = rng.uniform(0.05, 2.0 * math.pi - 0.05, n)
    sweep = np.where(np.abs(sweep - math.pi) < 0.05, sweep + 0.1, sweep)
    r1 = np.stack([radius1 * np.cos(angle1), radius1 * np.sin(angle1)], axis=1)
    r2 = np.stack([radius2 * np.cos(angle1 + sweep), radius2 * np.sin(angle1 + sweep)], axis=1)
    tof = np.exp(rng.uniform(math.log(60.0), math.log(86400.0), n))
    prograde = rng.uniform(size=n) < 0.7
    return r1, r2, tof, prograde


def bench_lambert(batch: int, seconds: float, repeats: int, baseline: float) -> dict[str, Any]:
    from orbit_env.lambert import lambert, lambert_batch

    r1, r2, tof, prograde = _lambert_problems(batch)
    chunk = min(batch, 200)

    def scalar() -> int:
        for i in range(chunk):
            lambert(r1[i], r2[i], tof[i], prograde=bool(prograde[i]))
        return chunk

    def batched() -> int:
        solution = lambert_batch(r1, r2, tof, prograde=prograde)
        return len(solution)

    branches = dict(zip(*np.unique(lambert_batch(r1, r2, tof, prograde=prograde).branch, return_counts=True)))
    return {
        "problems": {"count": batch, "branches": {str(k): int(v) for k, v in branches.items()}},
        "scalar": _with_ratio({"solves_per_s": rate(scalar, seconds, repeats)}, "solves_per_s", baseline),
        "batched": _with_ratio({"n": batch, "solves_per_s": rate(batched, seconds, repeats)}, "solves_per_s", baseline),
    }


def bench_controllers(scenario_ids, baseline, control_steps: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """One episode of each method that loads, on each scenario (its strict-protocol scenario)."""
    try:
        from baselines.methods import available_methods, load_method
        from baselines.harness import run_episode
    except ImportError as error:
        return [{"skipped": f"baselines not importable: {error}"}]
    rows = []
    for name in available_methods():
        try:
            factory = load_method(name)
        except Exception as error:  # noqa: BLE001  (a method being written may fail in any way)
            rows.append({"method": name, "skipped": f"does not load: {type(error).__name__}: {error}"})
            continue
        for scenario_id in scenario_ids:
            scenario = SCENARIOS[scenario_id]
            if control_steps and scenario_id in control_steps:
                scenario = scenario.replace(control_step=control_steps[scenario_id],
                                            max_integration_step=control_steps[scenario_id])
            try:
                if hasattr(factory, "scenario_for_protocol"):
                    scenario = factory.scenario_for_protocol(scenario, "strict")
                start = time.perf_counter()
                policy = factory(scenario)
                built = time.perf_counter()
                episode = run_episode(policy, scenario, method=name)
                end = time.perf_counter()
            except Exception as error:  # noqa: BLE001
                rows.append({"method": name, "scenario": scenario_id, "skipped": f"{type(error).__name__}: {error}"})
                continue
            steps = len(episode.thrusts)
            rows.append(_with_ratio({
                "method": name, "scenario": scenario_id, "control_step_s": scenario.control_step,
                "build_seconds": built - start, "episode_seconds": end - built, "env_steps": steps,
                "env_steps_per_s": steps / (end - built),
            }, "env_steps_per_s", baseline))
    return rows


def bench_fuel_optimal(scenario: Scenario) -> dict[str, Any]:
    """Wall time of one minimum-fuel solve from scratch (the cache bypassed)."""
    try:
        from baselines.fuel_optimal import fuel_optimal_solution
    except ImportError as exc:
        return {"scenario": scenario.name, "skipped": f"baselines.fuel_optimal unavailable: {exc}"}
    start = time.perf_counter()
    solution = fuel_optimal_solution(scenario, use_cache=False)
    return {"scenario": scenario.name, "control_step_s": scenario.control_step,
            "seconds": time.perf_counter() - start, "delta_v_km_s": solution.delta_v}


def bench_ppo(scenario_id: str, batched_envs: int, rollout: int, rollouts: int, baseline: float,
              budget: float = 60.0) -> list[dict[str, Any]]:
    """PPO env-steps/s during learn(): steps / wall time of learn(), updates included.

    SB3's defaults (n_epochs=10, batch_size=64) except n_steps = rollout / num_envs, so every
    configuration collects ``rollout`` steps per update; ``rollouts`` updates, at most
    ``budget`` s each run. The last configuration is the environment stack ``train.py`` builds
    from the YAML entry of the scenario's id (shaping, error features, control step,
    normalization), so its cost is measured too.
    """
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import DummyVecEnv

        from agents.config import load_config
        from agents.train import make_vec_env
        from agents.vec_env import OrbitVecEnv
    except ImportError as error:
        return [{"skipped": f"torch / stable-baselines3 not importable: {error}"}]
    from orbit_env import ENV_IDS

    makers = {
        f"OrbitVecEnv (batched, N={batched_envs})": lambda: OrbitVecEnv(scenario_id, batched_envs),
        "OrbitVecEnv (batched, N=8)": lambda: OrbitVecEnv(scenario_id, 8),
        "DummyVecEnv (8 single envs)": lambda: DummyVecEnv([lambda: OrbitTransferEnv(scenario_id) for _ in range(8)]),
    }
    env_id = ENV_IDS.get(scenario_id)
    if env_id is not None:
        config = load_config(env_id)
        makers[f"train.py stack for {env_id} (8 envs)"] = lambda: make_vec_env(env_id, config, 8, 0)
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAfter(BaseCallback):
        """Ends learn() once ``budget`` s have passed: a guard for loaded machines."""

        def __init__(self, budget: float) -> None:
            super().__init__()
            self.budget, self.start, self.stopped = budget, time.perf_counter(), False

        def _on_step(self) -> bool:
            self.stopped = time.perf_counter() - self.start > self.budget
            return not self.stopped

    threads_before = torch.get_num_threads()
    rows = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            for label, make in makers.items():
                env = make()
                n = env.num_envs
                n_steps = max(rollout // n, 2)
                model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=min(64, n_steps * n),
                            policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0, verbose=0)
                total = n_steps * n * rollouts
                guard = StopAfter(budget)
                start = time.perf_counter()
                model.learn(total_timesteps=total, progress_bar=False, callback=guard)
                elapsed = time.perf_counter() - start
                env.close()
                rows.append(_with_ratio({
                    "vec_env": label, "num_envs": n, "torch_threads": threads, "n_steps": n_steps,
                    "n_epochs": model.n_epochs, "batch_size": model.batch_size,
                    "env_steps": model.num_timesteps, "seconds": elapsed, "stopped_at_budget": guard.stopped,
                    "env_steps_per_s": model.num_timesteps / elapsed,
                }, "env_steps_per_s", baseline))
    finally:
        torch.set_num_threads(threads_before)
    return rows


def bench_ppo_batched_stack(scenario_id: str, baseline: float, *, num_envs: int = 256, n_steps: int = 64,
                            batch_size: int = 4096, n_epochs: int = 4, rollouts: int | None = None,
                            warm_up: bool = True, repeats: int = 5, hyperparams: str | None = None) -> list[dict[str, Any]]:
    """PPO env-steps/s during learn() on ``train.py``'s stack with ``vec_env: batched``.

    The environment stack ``train.py`` builds from the YAML entry of the scenario's id in
    ``hyperparams`` (a recipe file; default agents/hyperparams/ppo.yml) (shaping,
    error features, control step, normalization) on one OrbitVecEnv of ``num_envs`` copies, with
    the large-batch PPO settings the batched env is for (``n_steps`` a rollout per copy,
    ``batch_size``, ``n_epochs``), 1 torch thread. With ``warm_up``, first as many updates as
    one episode lasts (every copy's first episode ends in them: the kernels' and the end-of-episode
    paths' first calls); then ``rollouts`` updates (default: enough for one more whole episode, so
    that its last step, where every copy finishes, is in the measurement), ``repeats`` times
    on the same model: the medians are reported, with their ranges. ``env_share`` is the
    fraction of learn()'s wall time spent in the VecEnv's ``step`` (normalization, shaping,
    features and the physics).
    """
    try:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.vec_env import VecEnvWrapper

        from agents.config import load_config
        from agents.train import make_vec_env
    except ImportError as error:
        return [{"skipped": f"torch / stable-baselines3 not importable: {error}"}]
    from orbit_env import ENV_IDS

    env_id = ENV_IDS.get(scenario_id)
    if env_id is None:
        return [{"skipped": f"{scenario_id} has no registered id"}]

    class StepClock(VecEnvWrapper):
        """Adds up the seconds spent in the wrapped VecEnv's step."""

        seconds = 0.0

        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            start = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - start
            return out

        def step_async(self, actions):
            start = time.perf_counter()
            self.venv.step_async(actions)
            self.seconds += time.perf_counter() - start

    config = {**load_config(env_id, hyperparams), "vec_env": "batched"}
    threads_before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = StepClock(make_vec_env(env_id, config, num_envs, 0))
        model = PPO("MlpPolicy", env, n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs,
                    gamma=float(config.get("gamma", 0.99)), policy_kwargs={"net_arch": list(config.get("net_arch", [64, 64]))},
                    device="cpu", seed=0, verbose=0)
        per_rollout = n_steps * num_envs
        env.reset()  # (learn() resets again)
        episode = int(np.max(env.get_attr("_n_steps")[0]))  # control steps of the longest episode
        per_episode = -(-episode // n_steps)  # updates that cover one episode
        rollouts = per_episode + 1 if rollouts is None else rollouts
        if warm_up:
            model.learn(total_timesteps=per_rollout * per_episode, progress_bar=False)
        runs = []  # (steps, seconds, seconds in the VecEnv) of each repeat
        for _ in range(repeats):
            env.seconds = 0.0
            steps_before = model.num_timesteps
            start = time.perf_counter()
            model.learn(total_timesteps=per_rollout * rollouts, progress_bar=False, reset_num_timesteps=False)
            runs.append((model.num_timesteps - steps_before, time.perf_counter() - start, env.seconds))
        env.close()
    finally:
        torch.set_num_threads(threads_before)
    rates = [steps / seconds for steps, seconds, _ in runs]
    shares = [in_env / seconds for _, seconds, in_env in runs]
    steps, elapsed, in_env = runs[rates.index(sorted(rates)[len(rates) // 2])]  # the median repeat's figures
    return [_with_ratio({
        "vec_env": f"train.py stack, batched, for {env_id} (N={num_envs})", "num_envs": num_envs, "torch_threads": 1,
        "hyperparams": hyperparams or "agents/hyperparams/ppo.yml",
        "n_steps": n_steps, "n_epochs": n_epochs, "batch_size": batch_size, "env_steps": steps, "seconds": elapsed,
        "episode_steps": episode, "repeats": len(runs), "env_steps_per_s": statistics.median(rates),
        "env_steps_per_s_range": [min(rates), max(rates)], "env_seconds": in_env,
        "env_share": statistics.median(shares), "env_share_range": [min(shares), max(shares)],
    }, "env_steps_per_s", baseline)]


# --------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------


def _print_rows(title: str, rows: list[dict[str, Any]], key: str, label: Callable[[dict], str]) -> None:
    print(f"\n== {title}")
    for row in rows:
        if "skipped" in row:
            print(f"  {label(row):52s} skipped: {row['skipped']}")
        else:
            print(f"  {label(row):52s} {row[key]:>14,.0f}/s  x{row['x_baseline']:,.1f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="orbit-env benchmark", description=__doc__.splitlines()[0].split(": ", 1)[1])
    parser.add_argument("--json", metavar="PATH", help="also write every figure to this JSON file")
    parser.add_argument("--quick", action="store_true", help="tiny sizes and short runs (for tests)")
    parser.add_argument("--seconds", type=float, help="length of one timing repeat, s (default 1; 0.05 with --quick)")
    parser.add_argument("--repeats", type=int, help="repeats per figure, the median is reported (default 5; 1 with --quick)")
    parser.add_argument("--scenario", default="paper-leo", choices=[k for k, v in SCENARIOS.items() if isinstance(v, Scenario)],
                        help="scenario of the baseline, batched and PPO sections (default paper-leo)")
    args = parser.parse_args(argv)
    quick = args.quick
    seconds = args.seconds if args.seconds is not None else (0.05 if quick else 1.0)
    repeats = args.repeats if args.repeats is not None else (1 if quick else 5)
    # NaN fails every comparison: test for the accepted range, not against the rejected one.
    if not (math.isfinite(seconds) and seconds > 0) or repeats < 1:
        parser.error(f"--seconds must be a finite number > 0 (got {seconds!r}) and --repeats >= 1 (got {repeats!r})")
    check_output_argument(parser, "--json", args.json)  # before any work, not after the timings
    sizes = QUICK_BATCH_SIZES if quick else BATCH_SIZES

    report: dict[str, Any] = {"machine": machine(), "settings": {
        "quick": quick, "seconds_per_repeat": seconds, "repeats": repeats, "scenario": args.scenario,
        "command": " ".join(["orbit-env", "benchmark", *(sys.argv[1:] if argv is None else argv)]),
    }}
    print(json.dumps(report["machine"]))
    report["baseline"] = bench_baseline(args.scenario, seconds, repeats)
    baseline = report["baseline"]["env_steps_per_s"]
    print(f"\n== baseline: {report['baseline']['name']}\n  {baseline:,.0f} env-steps/s")

    report["single_env"] = bench_single(seconds, repeats, baseline)
    _print_rows("single environment, gym.make (env-steps/s)", report["single_env"], "env_steps_per_s", lambda r: r["env_id"])

    family = [k for k, v in SCENARIOS.items() if not isinstance(v, Scenario)]
    report["batched"] = bench_batched([args.scenario], sizes, seconds, repeats, baseline)
    report["batched"] += bench_batched(family[:1], sizes[-1:], seconds, repeats, baseline)
    report["batched"] += bench_batched([args.scenario], sizes, seconds, repeats, baseline, perturbations="realistic")
    _print_rows("batched environment (env-steps/s, all copies)", report["batched"], "env_steps_per_s",
                lambda r: f"{r['scenario']} {r['backend']} N={r['num_envs']}"
                          + ("" if r["perturbations"] == "none" else f" under {r['perturbations']}"))

    report["sb3_vec_env"] = bench_sb3_vec_env(args.scenario, sizes, seconds, repeats, baseline)
    _print_rows("SB3 adapter agents.vec_env.OrbitVecEnv (env-steps/s)", report["sb3_vec_env"], "env_steps_per_s",
                lambda r: f"N={r.get('num_envs')} {r.get('backend')} full_info={r.get('full_info')}")

    report["lambert"] = bench_lambert(QUICK_LAMBERT_BATCH if quick else LAMBERT_BATCH, seconds, repeats, baseline)
    lam = report["lambert"]
    _print_rows("Lambert (solves/s)", [dict(lam["scalar"], name="scalar lambert"),
                                       dict(lam["batched"], name=f"lambert_batch, n={lam['batched']['n']}")],
                "solves_per_s", lambda r: r["name"])

    paper = [k for k, v in SCENARIOS.items() if isinstance(v, Scenario)]
    report["controllers"] = bench_controllers(paper[-1:] if quick else paper, baseline,
                                              {"paper-geo": 2.0} if quick else None)
    _print_rows("reference controllers, one episode each (env-steps/s)", report["controllers"], "env_steps_per_s",
                lambda r: f"{r['method']} {r.get('scenario', '')}")

    report["fuel_optimal"] = bench_fuel_optimal(
        SCENARIOS["paper-geo"].replace(control_step=2.0) if quick else SCENARIOS[args.scenario])
    fo = report["fuel_optimal"]
    print(f"\n== minimum-fuel floor solved from scratch (no cache)\n  {fo['scenario']}: "
          + (f"{fo['seconds']:.1f} s, delta-V {fo['delta_v_km_s']:.6f} km/s" if "seconds" in fo else fo["skipped"]))

    report["ppo"] = bench_ppo(args.scenario, 16 if quick else 64, 32 if quick else 2048, 2, baseline)
    report["ppo"] += bench_ppo_batched_stack(args.scenario, baseline, **(
        {"num_envs": 16, "n_steps": 8, "batch_size": 64, "n_epochs": 1, "rollouts": 1, "warm_up": False, "repeats": 1}
        if quick else {"repeats": repeats}))
    _print_rows("PPO learn(), MlpPolicy 64x64 (env-steps/s)", report["ppo"], "env_steps_per_s",
                lambda r: f"{r.get('vec_env')} torch threads={r.get('torch_threads')}"
                + (f", environment {r['env_share']:.1%} of learn()" if "env_share" in r else ""))

    if args.json:
        try:
            write_results_json(args.json, report)
        except ValueError as exc:
            print(f"orbit-env benchmark: error: {exc}", file=sys.stderr)
            return 1
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
