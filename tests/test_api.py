"""The Python policy API: `ldt.load_policy` in a plain gymnasium CarRacing-v3 loop takes `ldt eval`'s actions."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from test_eval_batched import make_tiny_dt

import ldt
from ldt.env.factory import make_env
from ldt.core.errors import UsageError
from ldt.env.lockstep import run_lockstep

STEPS = 25


@pytest.fixture(scope="module")
def tiny_dt(tmp_path_factory):
    return make_tiny_dt(tmp_path_factory.mktemp("api"))


def _readme_loop(policy_dir: str, seed: int) -> tuple[float, list[np.ndarray], float, object]:
    """The README's 10-line loop, in the stock env (cut at STEPS steps), recording the actions."""
    env = gym.make("CarRacing-v3", max_episode_steps=STEPS)
    policy = ldt.load_policy(policy_dir)
    obs, info = env.reset(seed=seed)
    policy.reset()
    reward, done, total, actions = None, False, 0.0, []
    while not done:
        action = policy.select_action(obs, reward)  # the reward of the previous step; None on the first
        obs, reward, terminated, truncated, info = env.step(action)
        total, done = total + reward, terminated or truncated
        actions.append(action)
    env.close()
    return total, actions, reward, policy


def test_the_readme_loop_takes_ldt_evals_actions(tiny_dt):
    dt, _, _ = tiny_dt
    total, actions, last_reward, policy = _readme_loop(str(dt), seed=4)
    assert len(actions) == STEPS and all(a.dtype == np.float32 and a.shape == (3,) for a in actions)
    # the return-to-go followed every reward given back (all but the last step's, which no call received)
    expected = policy.behaviour.target_return - (total - last_reward)
    assert policy.behaviour.return_to_go == pytest.approx(expected, abs=1e-6)
    # ldt eval's path (batched lockstep loop, stock env) with the same seed: the same actions and return
    envs = [make_env("stock", max_episode_steps=STEPS) for _ in range(2)]
    res = run_lockstep(envs, ldt.load_policy(str(dt)).behaviour, [(4, None), (5, None)], record_actions=True)
    np.testing.assert_allclose(np.stack(actions), res[0]["actions"], rtol=0, atol=1e-5)
    assert res[0]["return"] == pytest.approx(total, abs=1e-9)
    assert np.stack(actions)[:, 0].std() > 1e-3  # actions react to frames: the comparison can fail


def test_reward_must_be_given_back(tiny_dt):
    dt, _, _ = tiny_dt
    policy = ldt.load_policy(str(dt), target_return=100.0)
    env = gym.make("CarRacing-v3")
    obs, _ = env.reset(seed=1)
    with pytest.raises(UsageError, match="first step"):
        policy.select_action(obs, 1.0)
    policy.select_action(obs, None)
    with pytest.raises(UsageError, match="reward of the previous step"):
        policy.select_action(obs)
    policy.select_action(obs, 2.5)
    assert policy.behaviour.return_to_go == pytest.approx(97.5)
    # reset starts over: the target comes back, the first step takes no reward again
    policy.reset()
    assert policy.behaviour.return_to_go == pytest.approx(100.0)
    policy.select_action(obs, None)
    # SB3-style predict: (action, state); episode_start resets
    action, state = policy.predict(obs, episode_start=np.array([True]))
    assert action.shape == (3,) and state is None and policy.behaviour.t == 1
    action, _ = policy.predict(obs, reward=1.0)
    assert policy.behaviour.return_to_go == pytest.approx(99.0)
    env.close()


def test_load_policy_takes_any_eval_spec_and_checks_the_encoder(tiny_dt, tmp_path):
    dt, vae, other = tiny_dt
    env = gym.make("CarRacing-v3")
    obs, _ = env.reset(seed=2)
    pursuit = ldt.load_policy("pursuit:skill=1")
    pursuit.reset(seed=2, env=env)  # the scripted driver reads the simulator
    assert pursuit.select_action(obs, None).shape == (3,)
    env.close()
    assert ldt.load_policy(str(dt), encoder=str(vae)).config.model_type == "dt"
    from ldt.data.contracts import ContractError

    with pytest.raises(ContractError, match="refusing to mix"):
        ldt.load_policy(str(dt), encoder=str(other))
    with pytest.raises(UsageError, match="encoder"):
        ldt.load_policy("random", encoder=str(vae))


def test_import_ldt_stays_light():
    code = "import sys, ldt; assert 'torch' not in sys.modules, 'torch'; assert callable(ldt.load_policy)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
