"""A family's finite training set (``train_members``, as Procgen's ``num_levels``).

With ``train_members = N`` a family's episodes draw training members 0 .. N - 1 only, the same
objects each time (so their floors, solved once before training, serve every episode); without
it the family draws exactly as before. The learning aids that fly along the floor accept a family
only with a finite training set.
"""

import numpy as np
import pytest

from orbit_env import SCENARIOS, OrbitEnvInputError

FAMILY = SCENARIOS["random-leo"]


def test_a_finite_training_set_draws_only_its_members_and_the_same_objects():
    pooled = FAMILY.with_train_members(3)
    rng = np.random.default_rng(5)
    draws = [pooled.sample(rng) for _ in range(60)]
    assert {d.name for d in draws} == {f"random-leo/train/{i}" for i in range(3)}
    members = pooled.train_set()
    assert [m.name for m in members] == [f"random-leo/train/{i}" for i in range(3)]
    assert all(any(d is m for m in members) for d in draws)  # the same objects: cached plans stay
    assert members[1] == FAMILY.member("train", 1)  # member i is the family's own member i
    assert pooled.member("test", 4) == FAMILY.member("test", 4)


def test_without_a_training_set_the_family_draws_as_before():
    assert FAMILY.train_members is None
    a, b = np.random.default_rng(11), np.random.default_rng(11)
    assert [FAMILY.sample(a) for _ in range(3)] == [FAMILY._draw(b) for _ in range(3)]
    with pytest.raises(OrbitEnvInputError, match="no finite training set"):
        FAMILY.train_set()


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "8"])
def test_train_members_is_validated(bad):
    with pytest.raises(OrbitEnvInputError, match="train_members must be an integer >= 1 or None"):
        FAMILY.with_train_members(bad)


def test_the_floor_aids_take_a_family_only_with_a_training_set(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from agents.batched_wrappers import BatchedAidsError, batched_training_env
    from agents.config import ConfigError, check_config, load_config
    from agents.train import main

    recipe = load_config("orbit_env/PaperLEO-v0", "agents/hyperparams/ppo_residual.yml")
    with pytest.raises(BatchedAidsError, match="set train_members"):
        batched_training_env(FAMILY, recipe, 2)
    with pytest.raises(ConfigError, match="train_members needs vec_env: batched"):
        check_config({**recipe, "vec_env": "dummy", "train_members": 4}, "test")
    with pytest.raises(BatchedAidsError, match="is a single scenario"):
        batched_training_env(SCENARIOS["paper-geo"], {**recipe, "train_members": 4}, 2)
    for argv, message in (
            (["--env", "orbit_env/RandomLEO-v0", "--config", "agents/hyperparams/ppo_residual.yml",
              "--hyperparams", "train_members=null"], "set train_members"),
            (["--env", "orbit_env/PaperGEO-v0", "--hyperparams", "vec_env=batched", "train_members=4"],
             "train_members draws a family's members")):
        with pytest.raises(SystemExit) as exited:
            main([*argv, "--log-dir", str(tmp_path / "run")])
        assert exited.value.code == 2
        assert message in capsys.readouterr().err


def test_a_zero_residual_on_the_tracking_flies_the_training_member_to_success():
    # The family recipe's stack, one member (its floor is solved here, ~4 s), zero corrections:
    # each episode is the method floor_tracking on it, inside the tolerance, and all alike.
    pytest.importorskip("stable_baselines3")
    from agents.batched_wrappers import batched_training_env
    from agents.config import check_config, load_config

    config = check_config({**load_config("orbit_env/RandomLEO-v0", "agents/hyperparams/ppo_residual.yml"),
                           "train_members": 1}, "test")
    venv = batched_training_env(FAMILY, config, 4)
    venv.seed(0)
    venv.reset()
    finished = []
    for _ in range(700):
        _, _, dones, infos = venv.step(np.zeros((4, 2), np.float32))
        finished += [infos[i] for i in np.flatnonzero(dones)]
    assert len(finished) >= 8
    assert all(info["success"] for info in finished)
    assert len({round(info["delta_v"], 9) for info in finished}) == 1  # one member, each episode alike
