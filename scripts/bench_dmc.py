#!/usr/bin/env python3
"""The peer side of `auc bench sim`: dm_control 1.0.50's `env.step`, per physics step.

    python3 -m pip install mujoco==3.17.0 dm-control==1.0.50
    python3 scripts/bench_dmc.py [--steps 3000] [--passes 5]

For each DMC task it times `--steps` control steps of `env.step` with seeded uniform random
actions (episodes back to back; resets are not timed) and reports physics steps per second
(control steps x n_sub_steps / seconds), best of `--passes`. For reference it also times a bare
`mujoco.mj_step` loop over the same model from Python. Run it in the same session as
`cargo xtask auc bench sim` so that both see the same machine.
"""

import argparse
import json
import time

import mujoco
import numpy as np
from dm_control import suite

TASKS = [("walker", "walk"), ("cheetah", "run"), ("quadruped", "walk")]


def bench(domain, task, steps, passes):
    env = suite.load(domain, task, task_kwargs={"random": 0})
    spec = env.action_spec()
    n_sub = env._n_sub_steps  # dm_control keeps it private
    actions = np.random.RandomState(0).uniform(spec.minimum, spec.maximum, size=(steps, spec.shape[0]))
    best_env = best_bare = float("inf")
    for _ in range(passes):
        ts = env.reset()
        elapsed = 0.0
        for a in actions:
            if ts.last():
                ts = env.reset()
            t = time.perf_counter()
            ts = env.step(a)
            elapsed += time.perf_counter() - t
        best_env = min(best_env, elapsed)

        model, data = env.physics.model.ptr, env.physics.data.ptr
        t = time.perf_counter()
        for a in actions:
            data.ctrl[:] = a
            for _ in range(n_sub):
                mujoco.mj_step(model, data)
        best_bare = min(best_bare, time.perf_counter() - t)
    physics_steps = steps * n_sub
    return {
        "domain": f"{domain}-{task}",
        "n_sub_steps": n_sub,
        "dm_control_env_step_physics_steps_per_s": physics_steps / best_env,
        "python_bare_mj_step_physics_steps_per_s": physics_steps / best_bare,
    }


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--passes", type=int, default=5)
    parser.add_argument("--json")
    args = parser.parse_args()
    results = [bench(d, t, args.steps, args.passes) for d, t in TASKS]
    print(f"{'domain':<16} {'n_sub':>6} {'dm_control /s':>16} {'py mj_step /s':>16}")
    for r in results:
        print(f"{r['domain']:<16} {r['n_sub_steps']:>6} "
              f"{r['dm_control_env_step_physics_steps_per_s']:>16.0f} "
              f"{r['python_bare_mj_step_physics_steps_per_s']:>16.0f}")
    print(f"(physics steps per second; best of {args.passes} passes of {args.steps} control steps)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
