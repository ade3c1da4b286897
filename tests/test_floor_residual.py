"""The floor's plan as a learning aid: residual actions, plan-miss features and shaping.

``action_mode: floor_residual`` corrects the minimum-fuel floor's planned throttle (in logit
space) and steering with the policy's output; a zero output must then fly the floor itself, on every path that maps actions (the single
env's wrapper, the batched aids, ``PPOPolicy``). The plan miss (the first-order terminal error of
flying the rest of the plan) is checked against a second method: the environment itself flying
the plan from a perturbed state.
"""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.batched_wrappers import BatchedAidsError, batched_training_env  # noqa: E402
from agents.config import ConfigError, apply_overrides, check_config, load_config  # noqa: E402
from baselines.floor_plan import floor_plan  # noqa: E402
from agents.train import make_env, make_vec_env  # noqa: E402
from baselines.fuel_optimal import fuel_optimal_solution  # noqa: E402
from baselines.harness import run_episode  # noqa: E402
from orbit_env import SCENARIOS, OrbitTransferEnv  # noqa: E402

#: paper-geo at its registered 0.1 s step: its floor is cached (no solve in these tests).
GEO = SCENARIOS["paper-geo"]
GEO_KWARGS = {"control_step": GEO.control_step, "terminal_weight": 0.1}
RESIDUAL = {"action_mode": "floor_residual", "env_kwargs": GEO_KWARGS}


def test_plan_miss_is_the_terminal_state_of_flying_the_plan_through_the_environment():
    # Second method: the environment flies the rest of the plan open-loop from a perturbed state
    # (reset at a grid time with options); the first-order prediction must match its final state
    # to second order in the deviation.
    plan = floor_plan(GEO)
    assert fuel_optimal_solution(GEO).from_cache
    np.testing.assert_array_equal(plan.sensitivity[-1], np.eye(4))
    rng = np.random.default_rng(1)
    for k in (0, 700, 1990):
        deviation = np.array([0.3, 0.3 / 42164.0, 1e-4, 1e-4 / 42164.0]) * rng.uniform(-1.0, 1.0, 4)
        start = plan.states[k] + deviation
        env = OrbitTransferEnv(GEO)
        env.reset(options={"initial_state": start.tolist(), "initial_time": float(plan.times[k])})
        done = False
        step = k
        while not done:
            _, _, done, _, info = env.step(plan.thrust[step].astype(np.float32))
            step += 1
        flown = np.asarray(info["state"])
        predicted = plan.predicted_final_state(start, plan.times[k])
        miss = np.abs(flown - plan.states[-1])
        # The plan's float32 rounding in the env moves the end by ~1e-6 km, far below the miss.
        assert np.all(np.abs(flown - predicted) <= 1e-3 * miss + np.array([1e-5, 1e-9, 1e-8, 1e-12])), (k, flown, predicted)
        assert miss[0] > 1e-3  # the deviation did move the arrival (by > 1 m): the check is not vacuous


def test_step_lookup_puts_a_boundary_time_in_the_next_step_also_when_rounded_down():
    plan = floor_plan(GEO)
    times = plan.times
    assert plan.step_of(0.0) == 0 and plan.step_of(times[5]) == 5
    assert plan.step_of(times[5] - 1e-9) == 5  # float64 round-off of summed steps
    assert plan.step_of(np.float32(times[1500]) - 1e-5, resolution=1e-4) == 1500  # a float32 observation's
    assert plan.step_of(times[5] + 0.5 * (times[6] - times[5])) == 5
    assert plan.step_of(times[-1]) == len(times) - 2 and plan.boundary_of(times[-1]) == len(times) - 1
    np.testing.assert_array_equal(plan.step_of(np.array([-1.0, 1e9])), [0, len(times) - 2])


def test_zero_residual_flies_the_floor_on_the_single_the_batched_and_the_policy_paths():
    floor = fuel_optimal_solution(GEO)
    # The single environment's wrapper, with the plan shaping: constant along the floor's own
    # trajectory, so every shaping term is ~0.
    config = {**RESIDUAL, "shaping_weight": 1.0, "shaping_towards": "plan", "gamma": 1.0,
              "error_features": True, "plan_miss_features": True}
    env = make_env("orbit_env/PaperGEO-v0", config)
    obs, _ = env.reset(seed=0)
    shaping, done = [], False
    while not done:
        obs, _, done, _, info = env.step(np.zeros(2, np.float32))
        shaping.append(info["reward_shaping"])
    assert info["success"] and info["delta_v"] == pytest.approx(floor.delta_v, rel=1e-6)
    assert max(np.abs(shaping[:-1])) < 1e-3  # (the last step's potential is 0 by definition)
    np.testing.assert_allclose(obs[-4:], 0.0, atol=1e-2)  # the plan miss at t_f: the floor's own tiny miss
    # The batched aids.
    venv = batched_training_env(GEO, config, 2)
    venv.reset()
    for _ in range(len(floor.times) - 1):
        _, _, dones, infos = venv.step(np.zeros((2, 2), np.float32))
    assert dones.all() and all(i["success"] and i["delta_v"] == pytest.approx(floor.delta_v, rel=1e-6) for i in infos)
    # PPOPolicy (the evaluation path): a model whose mean output is exactly 0.
    from stable_baselines3 import PPO

    from agents.ppo import PPOPolicy

    from agents.train import zero_residual

    model = PPO("MlpPolicy", make_env("orbit_env/PaperGEO-v0", RESIDUAL), seed=0, device="cpu")
    zero_residual(model)  # as train.py starts a floor_residual run
    policy = PPOPolicy.from_model(model, action_mode="floor_residual", scenario=GEO, control_step=GEO.control_step)
    result = run_episode(policy, GEO)
    assert result.success and result.delta_v_km_s == pytest.approx(floor.delta_v, rel=1e-6)


def test_zero_residual_on_the_tracking_base_flies_the_floor_tracking_method_on_every_path():
    # residual_base: tracking corrects the floor-tracking thrust; a zero output is the method
    # floor_tracking (the same feedback, read from the same observation). Flown from a start off
    # the floor's trajectory (3 m/s outwards), where the tracking and the open-loop plan differ.
    from baselines.floor_plan import FloorTrackingController
    from stable_baselines3 import PPO

    from agents.ppo import PPOPolicy
    from agents.train import zero_residual

    start = (np.asarray(GEO.initial_state) + np.array([0.0, 0.0, 3e-3, 0.0])).tolist()
    options = {"initial_state": start, "initial_time": 0.0}
    config = check_config({**RESIDUAL, "residual_base": "tracking"}, "test")
    tracker = FloorTrackingController(GEO)
    env = OrbitTransferEnv(GEO)
    obs, _ = env.reset(options=options)
    done, first = False, True
    while not done:
        action, _ = tracker.predict(obs, episode_start=np.array([first]))
        first = False
        obs, _, done, _, reference = env.step(action)
    assert reference["success"]
    wrapped = make_env("orbit_env/PaperGEO-v0", config, monitor=False)
    wrapped.reset(seed=0, options=options)
    done = False
    while not done:
        _, _, terminated, truncated, info = wrapped.step(np.zeros(2, np.float32))
        done = terminated or truncated
    # The method picks each state component from the finer of two float32 encodings, the wrapper
    # rebuilds it from the target: the two feedbacks differ by metres, the flights by ~1e-8.
    assert info["success"] and info["delta_v"] == pytest.approx(reference["delta_v"], rel=1e-6)
    venv = batched_training_env(GEO, config, 2)
    venv.venv.set_options(options)
    venv.reset()
    for _ in range(int(round(GEO.t_f / GEO.control_step))):
        _, _, dones, infos = venv.step(np.zeros((2, 2), np.float32))
    assert dones.all()
    assert all(i["success"] and i["delta_v"] == pytest.approx(reference["delta_v"], rel=1e-6) for i in infos)
    # PPOPolicy, the evaluation path (a model whose mean output is exactly 0).
    model = PPO("MlpPolicy", make_env("orbit_env/PaperGEO-v0", config), seed=0, device="cpu")
    zero_residual(model)
    policy = PPOPolicy.from_model(model, action_mode="floor_residual", residual_base="tracking", scenario=GEO,
                                  control_step=GEO.control_step)
    env = OrbitTransferEnv(GEO)
    obs, _ = env.reset(options=options)
    done = False
    while not done:
        action, _ = policy.predict(obs)
        obs, _, done, _, info = env.step(action)
    assert info["success"] and info["delta_v"] == pytest.approx(reference["delta_v"], rel=1e-6)
    # and the open-loop plan (residual_base: plan) from that start is another flight
    assert not np.isclose(reference["delta_v"], fuel_optimal_solution(GEO).delta_v, rtol=1e-6)


def test_zero_residual_on_the_kalman_base_flies_floor_tracking_kf_under_model_error_on_every_path():
    # residual_base: tracking_kf corrects the floor tracked on a Kalman filter (one per copy); a
    # zero output is the method floor_tracking_kf. Flown under `realistic` (seeded), where the
    # filter's estimates matter: copy i of the batched env draws as the single env reset with seed + i.
    from baselines.floor_kalman import FloorKalmanController
    from orbit_env.perturbations import PerturbedOrbitTransferEnv
    from stable_baselines3 import PPO

    from agents.ppo import PPOPolicy
    from agents.train import zero_residual

    config = check_config({**RESIDUAL, "residual_base": "tracking_kf",
                           "env_kwargs": {**GEO_KWARGS, "perturbations": "realistic"}}, "test")
    seed = 4
    reference = []
    for i in range(2):
        result = run_episode(FloorKalmanController(GEO), GEO, env=PerturbedOrbitTransferEnv(GEO, perturbations="realistic"),
                             seed=seed + i)
        reference.append(result.delta_v_km_s)
    assert reference[0] != reference[1]  # two draws, not one flight
    wrapped = make_env("orbit_env/PaperGEO-v0", config, monitor=False)
    wrapped.reset(seed=seed)
    done = False
    while not done:
        _, _, terminated, truncated, info = wrapped.step(np.zeros(2, np.float32))
        done = terminated or truncated
    # The filter is told the float32 command the env gets, the method keeps its float64 one: ~1e-8.
    assert info["delta_v"] == pytest.approx(reference[0], rel=1e-6)
    venv = batched_training_env(GEO, config, 2)
    venv.seed(seed)
    venv.reset()
    for _ in range(int(round(GEO.t_f / GEO.control_step))):
        _, _, dones, infos = venv.step(np.zeros((2, 2), np.float32))
    assert dones.all()
    assert [i["delta_v"] for i in infos] == pytest.approx(reference, rel=1e-6)
    model = PPO("MlpPolicy", make_env("orbit_env/PaperGEO-v0", config), seed=0, device="cpu")
    zero_residual(model)
    policy = PPOPolicy.from_model(model, action_mode="floor_residual", residual_base="tracking_kf", scenario=GEO,
                                  control_step=GEO.control_step)
    flown = run_episode(policy, GEO, env=PerturbedOrbitTransferEnv(GEO, perturbations="realistic"), seed=seed)
    assert flown.delta_v_km_s == pytest.approx(reference[0], rel=1e-6)
    # one filter per copy of one scenario: a family is refused with the error family's message
    with pytest.raises(BatchedAidsError, match="residual_base 'tracking_kf' keeps one filter per copy of one scenario; "
                                               "the family 'random-leo' flies many"):
        batched_training_env("random-leo", {**config, "env_kwargs": {}}, 2)


def test_the_kalman_base_is_told_the_corrected_command():
    # A constant steering correction on the nominal flight: told it, the filter sees no pointing
    # error; not told (the second method: record_commands disabled), it reads the correction as one.
    from agents.wrappers import FloorResidualActions
    from baselines.floor_kalman import FloorKalmanController

    estimates = {}
    for told in (True, False):
        env = FloorResidualActions(OrbitTransferEnv(GEO), base="tracking_kf")
        env.reset(seed=0)
        env.action(np.zeros(2, np.float32))  # builds the filter
        if not told:
            env._kalman.record_commands = lambda actions: None
        env.reset(seed=0)
        done = False
        while not done:
            _, _, terminated, truncated, _ = env.step(np.array([0.0, 0.02], np.float32))
            done = terminated or truncated
        estimates[told] = env._kalman.filters.mean[0, 7]  # pointing, rad
        assert isinstance(env._kalman, FloorKalmanController)
    steering = np.pi * 0.1 * 0.02  # the correction: 0.36 degree
    assert abs(estimates[True]) < 0.01 * steering
    assert abs(estimates[False]) > 0.3 * steering


def test_residual_actions_correct_the_plan_in_throttle_logit_and_steering():
    from agents.wrappers import floor_residual_to_thrust

    planned = np.array([[0.6, 0.8], [0.0, 0.0], [0.3, 0.4]])  # a full burn, a coast, a switching step
    np.testing.assert_allclose(floor_residual_to_thrust(np.zeros((3, 2)), planned), planned, atol=1e-7)
    out = floor_residual_to_thrust(np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 0.5]]), planned, 0.1)
    np.testing.assert_allclose(out[0], 0.0, atol=1e-7)  # the burn switched off
    np.testing.assert_allclose(np.hypot(*out[1]), 1.0, rtol=1e-6)  # the coast switched on (prograde)
    angle = np.arctan2(0.3, 0.4) + np.pi * 0.1 * 0.5
    np.testing.assert_allclose(out[2], 0.5 * np.array([np.sin(angle), np.cos(angle)]), rtol=1e-6)
    assert out.dtype == np.float32
    # Zero-mean exploration noise hardly lowers a saturated burn's mean thrust (adding it to the
    # command, 0.4 sigma = 0.02 here) and costs a coast little (~EPS).
    from agents.wrappers import RESIDUAL_THROTTLE_EPS as EPS

    noise = np.random.default_rng(0).normal(0.0, 0.05, (20000, 2))
    burn = floor_residual_to_thrust(noise, np.array([0.6, 0.8]))
    coast = floor_residual_to_thrust(noise, np.array([0.0, 0.0]))
    assert np.mean(np.hypot(burn[:, 0], burn[:, 1])) > 1.0 - 2 * EPS
    assert np.mean(np.hypot(coast[:, 0], coast[:, 1])) < 2 * EPS
    assert np.all(np.hypot(*floor_residual_to_thrust(np.random.default_rng(1).uniform(-3, 3, (1000, 2)),
                                                     planned[[0] * 1000]).T) <= 1.0 + 1e-6)


def test_batched_and_per_copy_stacks_agree_with_residual_actions_and_plan_aids():
    from test_batched_training import _compare_stacks

    config = {**load_config("orbit_env/PaperGEO-v0"), "action_mode": "floor_residual", "action_deadzone": 0.0,
              "residual_scale": 0.2,
              "plan_miss_features": True, "predicted_miss_features": True, "shaping_towards": "plan"}
    assert _compare_stacks("orbit_env/PaperGEO-v0", config, 2, 250) >= 2  # (the floor at 1 s solved once: ~6 s)


def test_the_floor_aids_are_validated(tmp_path, capsys):
    config = load_config("orbit_env/PaperLEO-v0")
    for bad in ("residual_scale=0", "residual_scale=1.5", "action_mode=floor"):
        with pytest.raises(ConfigError, match=bad.split("=")[0]):
            apply_overrides(config, [bad])
    with pytest.raises(ConfigError, match="plan_miss_features needs error_features: true"):
        check_config({**config, "error_features": False, "predicted_miss_features": False,
                      "plan_miss_features": True}, "test")
    family = {**load_config("orbit_env/RandomLEO-v0"), "vec_env": "batched"}
    for extra, name in (({"action_mode": "floor_residual"}, "action_mode 'floor_residual'"),
                        ({"plan_miss_features": True}, "plan_miss_features"),
                        ({"shaping_towards": "plan"}, "shaping_towards 'plan'")):
        with pytest.raises(BatchedAidsError, match=f"{name} needs a single scenario or a finite training set"):
            make_vec_env("orbit_env/RandomLEO-v0", {**family, **extra}, 2, seed=0)
        # Any stack: train.py refuses it while planning the run, before the heavy imports.
        from agents.train import main

        with pytest.raises(SystemExit) as exited:
            main(["--env", "orbit_env/RandomLEO-v0", "--log-dir", str(tmp_path / "run"), "--hyperparams",
                  *(f"{k}={v}" for k, v in {**extra, "vec_env": "dummy"}.items())])
        assert exited.value.code == 2
        assert f"{name} needs a single scenario or a finite training set, and orbit_env/RandomLEO-v0 is the family" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="start_along 'reference' enters between its grid times"):
        check_config({**config, "vec_env": "batched", "action_mode": "floor_residual", "start_part_way": 0.5,
                      "start_along": "reference", "action_deadzone": 0.0}, "test")
    from agents.wrappers import FloorResidualActions

    for bad in (0.0, float("nan"), 1.5, "0.1"):
        with pytest.raises(ValueError, match="residual_scale must be a number in \\(0, 1\\]"):
            FloorResidualActions(OrbitTransferEnv(GEO), scale=bad)
    with pytest.raises(ValueError, match="residual_base must be one of \\('plan', 'tracking', 'tracking_kf'\\), got 'feedback'"):
        FloorResidualActions(OrbitTransferEnv(GEO), base="feedback")
    with pytest.raises(ConfigError, match="residual_base"):
        apply_overrides(config, ["residual_base=feedback"])
    with pytest.raises(ConfigError, match="residual_base 'tracking' needs action_mode: floor_residual"):
        check_config({**config, "residual_base": "tracking"}, "test")


def test_residual_deadzone_flies_the_base_within_it_and_keeps_the_full_range():
    from agents.wrappers import FloorResidualActions, floor_residual_to_thrust

    rng = np.random.default_rng(3)
    planned = np.stack([rng.uniform(-0.5, 0.5, 64), rng.uniform(0.0, 0.8, 64)], axis=-1)
    planned[:8] = 0.0  # coasts
    for snap in (True, False):
        base = floor_residual_to_thrust(np.zeros((64, 2)), planned, 0.1, snap=snap)
        small = rng.uniform(-0.03, 0.03, (64, 2))
        np.testing.assert_array_equal(floor_residual_to_thrust(small, planned, 0.1, snap=snap, deadzone=0.03), base)
        # Without the dead zone the same small outputs move the thrust (so the test could fail).
        assert np.abs(floor_residual_to_thrust(small, planned, 0.1, snap=snap) - base).max() > 1e-4
        for full in (np.ones((64, 2)), -np.ones((64, 2))):
            np.testing.assert_array_equal(floor_residual_to_thrust(full, planned, 0.1, snap=snap, deadzone=0.03),
                                          floor_residual_to_thrust(full, planned, 0.1, snap=snap))
        # Beyond it, the output is the plain mapping of the shrunk correction.
        a = rng.uniform(-1.0, 1.0, (64, 2))
        shrunk = np.sign(a) * np.maximum(np.abs(a) - 0.2, 0.0) / 0.8
        np.testing.assert_allclose(floor_residual_to_thrust(a, planned, 0.1, snap=snap, deadzone=0.2),
                                   floor_residual_to_thrust(shrunk, planned, 0.1, snap=snap), atol=1e-7)
    for bad in (-0.1, 0.5, float("nan"), True):
        with pytest.raises(ValueError, match="residual_deadzone must be a number in \\[0, 0.5\\)"):
            FloorResidualActions(OrbitTransferEnv(GEO), deadzone=bad)
    config = load_config("orbit_env/PaperGEO-v0")
    with pytest.raises(ConfigError, match="residual_deadzone"):
        apply_overrides({**config, **RESIDUAL}, ["residual_deadzone=0.5"])
    with pytest.raises(ConfigError, match="residual_deadzone 0.03 needs action_mode: floor_residual"):
        check_config({**config, "residual_deadzone": 0.03}, "test")


def test_residual_deadzone_reaches_every_path_that_maps_actions():
    # The single env's wrapper, the batched aids and PPOPolicy read it from the config.
    from agents.batched_wrappers import BatchedLearningAids
    from agents.ppo import policy_options
    from agents.wrappers import FloorResidualActions

    config = {**load_config("orbit_env/PaperGEO-v0"), **RESIDUAL, "residual_base": "tracking",
              "residual_deadzone": 0.05}
    env = make_env("orbit_env/PaperGEO-v0", config)
    while not isinstance(env, FloorResidualActions):
        env = env.env
    assert env.deadzone == 0.05
    venv = batched_training_env(GEO, {**config, "vec_env": "batched"}, 2)
    while not isinstance(venv, BatchedLearningAids):
        venv = venv.venv
    assert venv.residual_deadzone == 0.05
    from agents.provenance import TrainedOn

    options = policy_options(config, TrainedOn.of(GEO), GEO)
    assert options["residual_deadzone"] == 0.05


@pytest.mark.parametrize("scenario_id", ["paper-leo", "paper-geo"])
def test_each_shipped_residual_model_succeeds_within_the_issue_margin_of_the_floor(scenario_id, paper_episode):
    # The PPO issue's aim: <= 1.02 x the floor on paper-leo, <= 1.002 x on paper-geo, and no more
    # than the strict sliding mode (measured 1.0005 x and 1.0000 x; paper-geo's strict sliding mode
    # is 1.00001 x). The plan comes from the model's folder, not a solve.
    from agents.floor_plan import PLAN_FILE
    from agents.ppo import shipped_model_dir, shipped_residual_policy

    assert (shipped_model_dir(scenario_id, "residual") / PLAN_FILE).is_file()
    scenario = shipped_residual_policy.scenario_for_protocol(SCENARIOS[scenario_id], "strict")
    result = run_episode(shipped_residual_policy(scenario), scenario)
    floor = fuel_optimal_solution(SCENARIOS[scenario_id]).delta_v
    assert result.success, result.terminal_error
    assert result.delta_v_km_s <= {"paper-leo": 1.02, "paper-geo": 1.002}[scenario_id] * floor
    assert result.delta_v_km_s <= paper_episode("sliding_mode_strict", scenario_id, "strict").delta_v_km_s


def test_a_saved_plan_is_loaded_only_for_its_own_scenario(tmp_path):
    import agents.floor_plan as fp

    path = fp.save_plan(tmp_path, GEO)
    assert path.name == fp.PLAN_FILE
    original = fp._PLANS.pop(GEO)
    try:
        assert fp.preload_plan(tmp_path, GEO)
        loaded = fp.floor_plan(GEO)
        np.testing.assert_array_equal(loaded.thrust, original.thrust)
        np.testing.assert_array_equal(loaded.sensitivity, original.sensitivity)
    finally:
        fp._PLANS[GEO] = original
    other = GEO.replace(thrust_limit=GEO.thrust_limit * 1.01)
    assert not fp.preload_plan(tmp_path, other) and other not in fp._PLANS
    assert not fp.preload_plan(tmp_path, GEO.replace(control_step=2.0))  # (a step no other test plans on)
    (tmp_path / fp.PLAN_FILE).write_bytes(b"not a plan")
    assert not fp.preload_plan(tmp_path, other)


def test_a_residual_run_saves_its_plan_and_starts_with_one_log_std_per_output(tmp_path):
    from stable_baselines3 import PPO

    from agents.floor_plan import PLAN_FILE, plan_key
    from agents.train import main

    run = tmp_path / "run"
    assert main(["--env", "orbit_env/PaperGEO-v0", "--config", "agents/hyperparams/ppo_residual.yml", "--log-dir",
                 str(run), "--timesteps", "64", "--n-envs", "2", "--no-progress-bar", "--hyperparams", "n_steps=32",
                 "batch_size=64", "n_epochs=1", "learning_rate=1e-9", "log_std_init=[-5.0, -4.0]",
                 "env_kwargs={control_step: 0.1, terminal_weight: 0.1}"]) == 0
    with np.load(run / PLAN_FILE) as data:
        assert str(data["key"]) == plan_key(GEO)  # the cached floor's scenario: nothing was solved
    model = PPO.load(run / "model.zip", device="cpu", custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
    np.testing.assert_allclose(model.policy.log_std.detach().numpy(), [-5.0, -4.0], atol=1e-4)
    assert float(model.policy.action_net.weight.detach().abs().max()) < 1e-4  # started from zero, barely moved


def test_the_shipped_family_residual_flies_held_out_members_within_the_issue_margin():
    # One policy for random-leo (trained on 32 training members), on test members it never saw:
    # the PPO issue's aim is >= 90 % success at a median <= 1.10 x each member's floor over the
    # split (docs/ppo.md: 100 %, 1.002 x); two members here (time), each must succeed within 1.10 x.
    from agents.ppo import shipped_residual_policy

    family = SCENARIOS["random-leo"]
    assert shipped_residual_policy.trained_on("random-leo").kind == "family"
    for index in (0, 57):
        member = family.member("test", index)
        result = run_episode(shipped_residual_policy(member), member)
        floor = fuel_optimal_solution(member)
        assert floor.from_cache
        assert result.success, (index, result.terminal_error)
        assert result.delta_v_km_s <= 1.10 * floor.delta_v


def test_the_report_scores_a_family_run_on_its_checkpoint_task():
    # agents.report (the seed tables, and a sweep's report.md) flies a family-trained run on the
    # member its checkpoint evaluations fly, reset(seed=0)'s draw; it used to refuse the family id.
    from agents.ppo import shipped_model_dir
    from agents.report import summarize

    (row,) = summarize([shipped_model_dir("random-leo", "residual")])
    assert row["success"] and 1.0 <= row["ratio_to_floor"] <= 1.02
