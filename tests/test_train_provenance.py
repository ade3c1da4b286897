"""A learned policy knows what it was trained on and refuses anything else (agents.provenance).

The shipped models predate the recorded ``trained_on``: theirs is derived from their config.yml,
and they must load and act exactly as before.
"""

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from agents.errors import ModelLoadError, ScenarioMismatchError  # noqa: E402
from agents.ppo import MODELS_DIR, PPOPolicy, shipped_model_dir, shipped_policy  # noqa: E402
from agents.provenance import (  # noqa: E402
    FAMILY_OTHER_FIELDS,
    FAMILY_PHYSICS_FIELDS,
    SCENARIO_OTHER_FIELDS,
    SCENARIO_PHYSICS_FIELDS,
    TrainedOn,
    scenario_fingerprint,
)
from orbit_env import G0, SCENARIOS, OrbitTransferEnv, Scenario, ScenarioFamily  # noqa: E402

SHIPPED = [sid for sid in SCENARIOS if (shipped_model_dir(sid) / "model.zip").is_file()]
LEO, GEO = SCENARIOS["paper-leo"], SCENARIOS["paper-geo"]


def test_the_shipped_models_are_there():
    # The tests below parametrize over them: an empty list would test nothing.
    assert SHIPPED == ["paper-leo", "paper-geo"]


@pytest.mark.parametrize("cls, physics, other", [(Scenario, SCENARIO_PHYSICS_FIELDS, SCENARIO_OTHER_FIELDS),
                                                 (ScenarioFamily, FAMILY_PHYSICS_FIELDS, FAMILY_OTHER_FIELDS)])
def test_every_field_is_fingerprinted_or_left_out_for_a_stated_reason(cls, physics, other):
    names = {f.name for f in dataclasses.fields(cls)}
    assert not set(physics) & set(other)
    # A field added to orbit_env's dataclass must be classified here before it can go unnoticed.
    assert names == set(physics) | set(other), names ^ (set(physics) | set(other))
    assert all(reason for reason in other.values())


#: One change of each physics field of Example 1 (each still a valid scenario).
PHYSICS_CHANGES = {
    "initial_state": {"initial_state": (6779.0, *LEO.initial_state[1:])},
    "target_state": {"target_state": (7400.0, *LEO.target_state[1:])},
    "t_f": {"t_f": LEO.t_f + 1e-9},
    "thrust_limit": {"thrust_limit": 0.05 * G0},
    "enforced": {"enforced": (True, False, True, True)},
    "overrun": {"overrun": 100.0},
    "position_tolerance": {"position_tolerance": 2.0},
    "velocity_tolerance": {"velocity_tolerance": 2e-3},
    "mu": {"mu": LEO.mu * (1 + 1e-12)},
}


def test_each_physics_field_is_covered_by_a_change_below():
    assert set(PHYSICS_CHANGES) == set(SCENARIO_PHYSICS_FIELDS)


@pytest.mark.parametrize("field", sorted(PHYSICS_CHANGES))
def test_the_fingerprint_sees_every_physics_field_exactly(field):
    changed = LEO.replace(**PHYSICS_CHANGES[field])
    assert scenario_fingerprint(changed) != scenario_fingerprint(LEO)
    trained = TrainedOn.of(LEO)
    with pytest.raises(ScenarioMismatchError, match=rf"differs in {field} \(trained"):
        trained.check(changed)


def test_the_fingerprint_ignores_name_description_and_numerics():
    same = LEO.replace(name="my-leo", description="renamed", max_integration_step=0.5)
    assert scenario_fingerprint(same) == scenario_fingerprint(LEO)
    TrainedOn.of(LEO).check(same)  # accepted: the same problem under another name
    assert len(scenario_fingerprint(LEO)) == 64 and scenario_fingerprint(LEO) != scenario_fingerprint(GEO)


def test_trained_on_round_trips_through_its_record_and_detects_edits():
    trained = TrainedOn.of(GEO.replace(control_step=1.0))
    record = trained.as_dict()
    assert TrainedOn.from_dict(record, "here") == trained
    assert record["fingerprint"] == scenario_fingerprint(GEO) and record["control_step"] == 1.0
    edited = dict(record, fields=dict(record["fields"], thrust_limit=0.5 * GEO.thrust_limit))
    with pytest.raises(ModelLoadError, match="edited or corrupted"):
        TrainedOn.from_dict(edited, "here")
    with pytest.raises(ModelLoadError, match="kind must be one of"):
        TrainedOn.from_dict(dict(record, kind="planet"), "here")
    with pytest.raises(ModelLoadError, match="control_step must be a number > 0"):
        TrainedOn.from_dict(dict(record, control_step=math.nan), "here")


@pytest.mark.parametrize("scenario_id", SHIPPED)
def test_each_shipped_model_derives_what_it_was_trained_on_from_its_config(scenario_id):
    trained = shipped_policy.trained_on(scenario_id)
    assert trained.kind == "scenario" and trained.name == scenario_id
    assert trained.fingerprint == scenario_fingerprint(SCENARIOS[scenario_id])
    assert trained.control_step == {"paper-leo": 30.0, "paper-geo": 1.0}[scenario_id]


VARIANTS = {
    "half thrust (0.05 g)": ({"thrust_limit": 0.05 * G0}, "thrust_limit"),
    "another final radius": ({"target_state": None}, "target_state"),
    "twice the position tolerance": ({"position_tolerance": 2.0}, "position_tolerance"),
}


@pytest.mark.parametrize("scenario_id", SHIPPED)
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_a_shipped_model_refuses_a_variant_of_its_scenario(scenario_id, variant):
    changes, field = VARIANTS[variant]
    base = shipped_policy.scenario_for_protocol(SCENARIOS[scenario_id], "strict")
    if "target_state" in changes:
        changes = {"target_state": (base.target_state[0] + 50.0, *base.target_state[1:])}
        if base.reference == "final_orbit":  # GEO: the kick happens on the final circle, so move both
            changes["initial_state"] = (base.initial_state[0] + 50.0, *base.initial_state[1:])
    scenario = base.replace(**changes)
    assert scenario.name == scenario_id  # replace() keeps the name: the lookup by name still finds the model
    with pytest.raises(ScenarioMismatchError) as caught:
        shipped_policy(scenario)
    message = str(caught.value)
    assert isinstance(caught.value, ValueError)
    assert f"the shipped PPO model for {scenario_id!r} was trained on scenario {scenario_id!r}" in message
    assert f": it differs in " in message and f"{field} (trained" in message


@pytest.mark.parametrize("scenario_id", SHIPPED)
def test_a_shipped_model_refuses_another_control_step_and_says_how_to_fly_it(scenario_id):
    trained_step = shipped_policy.trained_on(scenario_id).control_step
    scenario = SCENARIOS[scenario_id].replace(control_step=trained_step / 2)
    with pytest.raises(ScenarioMismatchError, match=rf"control_step \(trained {trained_step!r} s, got "
                                                    rf"{trained_step / 2!r} s; \.replace\(control_step={trained_step!r}\)"):
        shipped_policy(scenario)


def test_shipped_policy_takes_a_scenario_id():
    # Was: TypeError: str.replace() takes no keyword arguments.
    by_id = shipped_policy("paper-geo")
    flown = shipped_policy.scenario_for_protocol(GEO, "strict")
    by_scenario = shipped_policy(flown)
    assert by_id.control_step == 1.0 and by_id.scenario == flown
    obs, _ = OrbitTransferEnv(flown).reset(seed=0)
    np.testing.assert_array_equal(by_id.predict(obs)[0], by_scenario.predict(obs)[0])
    with pytest.raises(ModelLoadError, match="no shipped PPO model for 'random-leo'"):
        shipped_policy("random-leo")


def test_shipped_policy_finds_the_family_of_a_member_named_otherwise(family_contains):
    member = SCENARIOS["random-leo"].sample(np.random.default_rng(0)).replace(name="random-leo/mine")
    # No family model is shipped: the lookup reaches the family's folder and says so.
    with pytest.raises(ModelLoadError, match="no shipped PPO model for 'random-leo'"):
        shipped_policy(member)
    with pytest.raises(ModelLoadError, match="no Gymnasium id"):
        shipped_policy("nowhere")


@pytest.mark.parametrize("scenario_id", SHIPPED)
def test_each_shipped_model_acts_as_plain_sb3_with_its_saved_statistics(scenario_id):
    """The loader adds checks, not behaviour: the same actions as SB3's own load of the files."""
    from stable_baselines3 import PPO

    from agents.features import error_features
    from orbit_env import ObservationScale

    folder = shipped_model_dir(scenario_id)
    model = PPO.load(folder / "model.zip", device="cpu",
                     custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
    with np.load(folder / "vecnormalize.npz", allow_pickle=False) as data:  # the statistics as plain arrays
        mean, var, epsilon, clip = (data[name] for name in ("obs_mean", "obs_var", "epsilon", "clip_obs"))
    def normalize(obs):  # VecNormalize.normalize_obs's formula
        return np.clip((obs - mean) / np.sqrt(var + epsilon), -clip, clip).astype(np.float32)
    flown = shipped_policy.scenario_for_protocol(SCENARIOS[scenario_id], "strict")
    policy = shipped_policy(flown)
    scale, predicted = ObservationScale.for_scenario(flown), scenario_id == "paper-leo"
    env = OrbitTransferEnv(flown)
    obs, _ = env.reset(seed=0)
    for _ in range(25):
        features = error_features(obs, scale, flown, predicted=predicted)
        expected, _ = model.predict(normalize(np.concatenate([obs, features])), deterministic=True)
        if policy.action_deadzone:  # the recipe's action mapping, applied after the network
            from agents.wrappers import deadzone_to_thrust

            expected = deadzone_to_thrust(expected, policy.action_deadzone)
        action, _ = policy.predict(obs)
        np.testing.assert_array_equal(action, expected)
        obs, *_ = env.step(action)


# -- families -------------------------------------------------------------------------------------


def _in_family(family, scenario):
    """A stand-in for ScenarioFamily.contains: radii in range, the family's physics."""
    r0, rf = scenario.initial_state[0], scenario.target_state[0]
    final = getattr(family, "final_radius_range", family.radius_range)
    return (family.radius_range[0] <= r0 <= family.radius_range[1] and final[0] <= rf <= final[1]
            and scenario.thrust_limit == family.thrust_limit and scenario.mu == family.mu)


@pytest.fixture
def family_contains(monkeypatch):
    """ScenarioFamily.contains: orbit_env's own where it has one (another owner adds it), else a stand-in."""
    if getattr(ScenarioFamily, "contains", None) is None:
        monkeypatch.setattr(ScenarioFamily, "contains", _in_family, raising=False)


def test_a_family_trained_policy_accepts_its_members_and_nothing_else(family_contains):
    family = SCENARIOS["random-leo"]
    trained = TrainedOn.of(family)
    assert trained.kind == "family" and trained.fingerprint == scenario_fingerprint(family)
    rng = np.random.default_rng(0)
    for _ in range(3):
        trained.check(family.sample(rng))
    trained.check(family)
    member = family.sample(rng)
    far = member.replace(target_state=(9000.0, *member.target_state[1:]))
    with pytest.raises(ScenarioMismatchError, match="is not a member of the family"):
        trained.check(far)
    with pytest.raises(ScenarioMismatchError, match="control_step"):
        trained.check(member.replace(control_step=1.0))
    # A single scenario's policy is not a family's, and the other way round.
    with pytest.raises(ScenarioMismatchError, match="trained on a scenario flies one scenario"):
        TrainedOn.of(member).check(family)
    with pytest.raises(ScenarioMismatchError, match="differs in"):
        trained.check(dataclasses.replace(family, radius_range=(6700.0, 7600.0)))


def test_a_family_trained_policy_refuses_when_membership_cannot_be_checked(monkeypatch):
    monkeypatch.setattr(ScenarioFamily, "contains", None, raising=False)
    family = SCENARIOS["random-leo"]
    with pytest.raises(ScenarioMismatchError, match="has no contains"):
        TrainedOn.of(family).check(family.sample(np.random.default_rng(0)))


def test_a_family_trained_policy_refuses_a_changed_registered_family(family_contains, monkeypatch):
    family = SCENARIOS["random-leo"]
    trained = TrainedOn.of(family)
    monkeypatch.setitem(SCENARIOS, "random-leo", dataclasses.replace(family, thrust_limit=0.2 * G0))
    with pytest.raises(ScenarioMismatchError, match="has changed since this policy was trained"):
        trained.check(family.sample(np.random.default_rng(0)))


def test_a_family_trained_run_flies_a_member_in_the_observation_scale_it_trained_in(tmp_path, family_contains):
    import gymnasium as gym

    from agents.features import ErrorFeatures
    from agents.train import main

    run = tmp_path / "random-leo"
    assert main(["--env", "orbit_env/RandomLEO-v0", "--log-dir", str(run), "--timesteps", "128",
                 "--checkpoint-freq", "128", "--n-envs", "2", "--no-progress-bar",
                 "--hyperparams", "n_steps=64", "batch_size=64", "n_epochs=1"]) == 0
    # What training saw: the family's observation scale, the member's errors.
    env = ErrorFeatures(gym.make("orbit_env/RandomLEO-v0", control_step=10.0), predicted=True)
    train_obs, _ = env.reset(seed=5)
    member = env.unwrapped.scenario
    policy = PPOPolicy.from_run_folder(run, member)
    assert policy.trained_on.kind == "family" and policy.trained_on.name == "random-leo"
    # What the harness gives: an environment of the member alone, in the member's own scale.
    harness_obs, _ = OrbitTransferEnv(member).reset(seed=0)
    assert not np.allclose(harness_obs, train_obs[:12], rtol=1e-3)
    expected, _ = policy.model.predict(policy.normalization.normalize_obs(train_obs), deterministic=True)
    action, _ = policy.predict(harness_obs)
    np.testing.assert_allclose(action, expected, atol=1e-5)
    with pytest.raises(ModelLoadError, match="flies one scenario at a time"):
        PPOPolicy.from_run_folder(run, "random-leo")
    with pytest.raises(ScenarioMismatchError, match="not a member"):
        PPOPolicy.from_run_folder(run, member.replace(target_state=(9000.0, *member.target_state[1:])))


def test_the_model_and_its_wrappers_must_agree(tmp_path):
    folder = MODELS_DIR / "orbit_env__PaperGEO-v0"
    # The GEO model takes 12 + 4 entries; a loader told it has predicted-miss features must refuse.
    with pytest.raises(ModelLoadError, match=r"takes observations of shape \(16,\).*give \(20,\)"):
        PPOPolicy(folder / "model.zip", feature_scenario=GEO.replace(control_step=1.0), predicted_miss=True)
    with pytest.raises(ModelLoadError, match=r"give \(12,\)"):
        PPOPolicy(folder / "model.zip")


@pytest.mark.parametrize("scenario_id", SHIPPED)
def test_a_shipped_model_refuses_when_its_registered_scenario_has_changed(scenario_id, monkeypatch):
    # Every shipped config.yml records what it was trained on, so the change is named.
    monkeypatch.setitem(SCENARIOS, scenario_id, SCENARIOS[scenario_id].replace(velocity_tolerance=5e-3))
    with pytest.raises(ScenarioMismatchError, match="differs in velocity_tolerance"):
        shipped_policy(scenario_id)
