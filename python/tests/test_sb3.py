"""Stable-Baselines3's DQN, from PyPI, learns on xfer/right-v0 through the
Gymnasium door and beats blind go on the same held-out traffic. Small, not a
benchmark: a bounded number of steps, one seed."""

import gymnasium
import pytest

import xfer_gym  # noqa: F401  (registers the environments)

torch = pytest.importorskip("torch")
sb3 = pytest.importorskip("stable_baselines3")

TRAIN_STEPS = 3000
EVAL_EPISODES = 150
EVAL_SEED = 1_000_003


def success_rate(env, act, episodes, seed):
    successes = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed) if i == 0 else env.reset()
        while True:
            obs, _, terminated, truncated, info = env.step(act(obs))
            if terminated or truncated:
                successes += info["outcome"] == "success"
                break
    return successes / episodes


def test_sb3_dqn_learns_on_right_and_beats_blind_go():
    torch.set_num_threads(1)
    env = gymnasium.make("xfer/right-v0")
    try:
        model = sb3.DQN(
            "MlpPolicy", env, seed=0, device="cpu", learning_rate=1e-3,
            buffer_size=TRAIN_STEPS, learning_starts=300, batch_size=64, gamma=0.95,
            train_freq=1, target_update_interval=250, exploration_fraction=0.3,
            exploration_final_eps=0.05, policy_kwargs={"net_arch": [128, 64]},
        )
        model.learn(total_timesteps=TRAIN_STEPS)
        learned = success_rate(
            env, lambda o: int(model.predict(o, deterministic=True)[0]), EVAL_EPISODES, EVAL_SEED
        )
        blind = success_rate(env, lambda o: 0, EVAL_EPISODES, EVAL_SEED)
    finally:
        env.close()
    print(f"DQN {learned:.3f} vs go {blind:.3f} over {EVAL_EPISODES} episodes")
    assert learned > blind + 0.05, f"DQN {learned:.3f} did not beat blind go {blind:.3f}"
