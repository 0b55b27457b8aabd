"""An xfer policy played through the Gymnasium environment decides as `xfer
sim` does on the same seed, episode by episode: outcome, decisions, steps,
reward and time to cross."""

import gymnasium
import pytest

import xfer_gym
from conftest import RECORDING, xfer_sim_episodes


def play_through_gym(env, policy, episodes, seed, threshold=None):
    rows = []
    for i in range(episodes):
        _, info = env.reset(seed=seed) if i == 0 else env.reset()
        assert info["episode_index"] == i
        assert info["episode_seed"] == xfer_gym.derive_seed(seed, i)
        decisions, steps, reward = 0, 0, 0.0
        while True:
            action = env.unwrapped.policy_action(policy, threshold)
            _, r, terminated, truncated, info = env.step(action)
            decisions += 1
            steps += info["steps"]
            reward += r
            if terminated or truncated:
                assert truncated == (info["outcome"] == "timeout")
                rows.append({
                    "episode": i,
                    "episode_seed": xfer_gym.derive_seed(seed, i),
                    "outcome": info["outcome"],
                    "decisions": decisions,
                    "steps": steps,
                    "reward": reward,
                    "time_to_cross": info.get("time_to_cross"),
                })
                break
    return rows


def assert_same(gym_rows, sim_rows):
    assert len(gym_rows) == len(sim_rows)
    for g, s in zip(gym_rows, sim_rows):
        where = f"episode {s['episode']}"
        assert g["episode_seed"] == int(s["episode_seed"]), where
        assert g["outcome"] == s["outcome"], where
        assert g["decisions"] == int(s["decisions"]), where
        assert g["steps"] == int(s["steps"]), where
        assert g["reward"] == float(s["reward"]), where
        expected = float(s["time_to_cross"]) if s["time_to_cross"] else None
        assert g["time_to_cross"] == expected, where


@pytest.mark.parametrize("task", xfer_gym.TASKS)
@pytest.mark.parametrize("policy", ["ttc", "go"])
def test_the_gym_env_decides_as_xfer_sim(task, policy, tmp_path):
    episodes, seed = 12, 7
    sim_rows = xfer_sim_episodes(task, policy, episodes, seed, tmp_path)
    env = gymnasium.make(f"xfer/{task}-v0")
    try:
        gym_rows = play_through_gym(env, policy, episodes, seed)
    finally:
        env.close()
    assert_same(gym_rows, sim_rows)
    # Not trivially equal: the episodes differ among themselves.
    assert len({(r["outcome"], r["steps"]) for r in sim_rows}) > 1 or policy == "go"


def test_settings_are_keyword_arguments_as_set_gives_them(tmp_path):
    sim_rows = xfer_sim_episodes("left", "ttc", 10, 3, tmp_path,
                                 settings=["arrival_probability=0.4", "lanes=2"])
    env = gymnasium.make("xfer/left-v0", arrival_probability=0.4, lanes=2)
    try:
        gym_rows = play_through_gym(env, "ttc", 10, 3)
    finally:
        env.close()
    assert_same(gym_rows, sim_rows)
    # ... and they matter: the default settings give other episodes.
    default_rows = xfer_sim_episodes("left", "ttc", 10, 3, tmp_path)
    assert [r["steps"] for r in default_rows] != [r["steps"] for r in sim_rows]


def test_a_recording_decides_as_xfer_sim(tmp_path):
    sim_rows = xfer_sim_episodes(RECORDING, "ttc", 15, 1, tmp_path)
    env = gymnasium.make("xfer/recorded-v0", path=RECORDING)
    try:
        gym_rows = play_through_gym(env, "ttc", 15, 1)
    finally:
        env.close()
    assert_same(gym_rows, sim_rows)


def test_episode_traffic_depends_on_the_seed_and_index_alone():
    env = gymnasium.make("xfer/forward-v0")
    try:
        obs_a = [env.reset(seed=5)[0]] + [env.reset()[0] for _ in range(3)]
        # Jump straight to episode 2 after other episodes of another seed.
        env.reset(seed=11)
        env.step(0)
        obs_b, info = env.reset(options={"episode": 2})
        assert info["base_seed"] == 11
        env.reset(seed=5)
        obs_c, info = env.reset(options={"episode": 2})
        assert info["episode_index"] == 2
    finally:
        env.close()
    assert (obs_c == obs_a[2]).all()
    assert not (obs_b == obs_a[2]).all()
    assert not all((obs_a[0] == o).all() for o in obs_a[1:])
