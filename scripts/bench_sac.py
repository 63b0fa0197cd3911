#!/usr/bin/env python3
"""The peer of `auc bench sac`: Stable-Baselines3 SAC gradient updates per second, CPU, one
thread, the same sizes (networks 2x256, batch 256, one gradient step per call, observation 25,
action 6), on a replay buffer of random transitions.

    python3 -m pip install stable-baselines3
    python3 scripts/bench_sac.py [--obs 25] [--act 6] [--updates 500]
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC


class Dummy(gym.Env):
    def __init__(self, obs, act):
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (obs,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act,), dtype=np.float32)

    def reset(self, seed=None, options=None):
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, False, False, {}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--obs", type=int, default=25)
    parser.add_argument("--act", type=int, default=6)
    parser.add_argument("--updates", type=int, default=500)
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = SAC("MlpPolicy", Dummy(args.obs, args.act), policy_kwargs=dict(net_arch=[256, 256]),
                batch_size=256, buffer_size=20_000, learning_starts=0, device="cpu", seed=0)
    from stable_baselines3.common.logger import configure
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(0)
    for _ in range(10_000):
        model.replay_buffer.add(
            rng.uniform(-1, 1, (1, args.obs)).astype(np.float32),
            rng.uniform(-1, 1, (1, args.obs)).astype(np.float32),
            rng.uniform(-1, 1, (1, args.act)).astype(np.float32),
            rng.uniform(-1, 1, (1,)).astype(np.float32),
            np.array([False]),
            [{}],
        )
    model.train(gradient_steps=20, batch_size=256)
    start = time.perf_counter()
    model.train(gradient_steps=args.updates, batch_size=256)
    seconds = time.perf_counter() - start
    rate = args.updates / seconds
    print(f"Stable-Baselines3 SAC updates: {rate:.1f}/s ({1e3 / rate:.2f} ms each; "
          f"networks [256, 256], batch 256, obs {args.obs}, act {args.act}, 1 thread)")


if __name__ == "__main__":
    main()
