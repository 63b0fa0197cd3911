#!/usr/bin/env python3
"""Records golden values from dm_control 1.0.50 for the Rust DMC environments' tests.

Run by hand (CI never runs it), from the repository root:

    python3 -m pip install mujoco==3.17.0 dm-control==1.0.50
    python3 scripts/golden_dmc.py            # writes sim/tests/golden/<task>.json

For each task it loads `suite.load(domain, task, task_kwargs={"random": seed})`, resets once and
records the MuJoCo integration state (`mj_getState(..., mjSTATE_INTEGRATION)`), qpos, qvel and the
flattened observation; then it steps a whole episode (1000 control steps) with recorded random
actions and records every reward, the flattened observation after every step (`observations`, one
row per step, the same flattening as the reset's), the final qpos/qvel and the final observation.

NumPy dispatches float64 `exp`/`log`/`arcsinh` to its own AVX-512 kernels where the CPU has them,
and to the C library (libm) elsewhere; the two differ in the last bit for some inputs, so
dm_control's walker reward is itself machine-dependent at the ULP level. The golden values are
recorded with NumPy's baseline (libm) dispatch, which is what the Rust side computes; the rewards
of NumPy's default dispatch on the recording machine are stored beside them
(`rewards_numpy_default`) so the tests can say how far apart the two are. Physics never reads a
reward, so states agree either way.
"""

import json
import os
import subprocess
import sys

TASKS = [("walker", "walk", 11), ("cheetah", "run", 12), ("quadruped", "walk", 13)]
EPISODE = 1000
# NumPy 2.x names of the dispatch targets that replace libm's exp/log/arcsinh on x86-64.
BASELINE_ENV = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}


def record(domain, task, seed):
    import mujoco
    import numpy as np
    from dm_control import suite

    env = suite.load(domain, task, task_kwargs={"random": seed})
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    spec = env.action_spec()

    def flat(obs):
        return np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in obs.values()])

    ts = env.reset()
    state = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    reset = {
        "integration_state": state.tolist(),
        "qpos": data.qpos.tolist(),
        "qvel": data.qvel.tolist(),
        "observation": flat(ts.observation).tolist(),
        "observation_keys": list(ts.observation.keys()),
    }
    actions = np.random.RandomState(seed + 1000).uniform(
        spec.minimum, spec.maximum, size=(EPISODE, spec.shape[0]))
    actions = np.round(actions, 6)  # short in JSON, still exact doubles
    rewards = []
    observations = []
    last = None
    for a in actions:
        last = env.step(a)
        rewards.append(float(last.reward))
        observations.append(flat(last.observation).tolist())
    assert last.last(), "the episode must end after exactly 1000 steps"
    return {
        "domain": domain,
        "task": task,
        "seed": seed,
        "versions": {"mujoco": mujoco.__version__, "numpy": np.__version__},
        "numpy_cpu_features": os.environ.get("NPY_DISABLE_CPU_FEATURES", "default"),
        "reset": reset,
        "actions": actions.tolist(),
        "rewards": rewards,
        "final_qpos": data.qpos.tolist(),
        "final_qvel": data.qvel.tolist(),
        "final_observation": flat(last.observation).tolist(),
        "observations": observations,
    }


def run_child(domain, task, seed, extra_env):
    env = dict(os.environ)
    env.update(extra_env)
    out = subprocess.run(
        [sys.executable, __file__, "--child", domain, task, str(seed)],
        env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def main():
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        print(json.dumps(record(sys.argv[2], sys.argv[3], int(sys.argv[4]))))
        return
    out_dir = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "sim", "tests", "golden")
    os.makedirs(out_dir, exist_ok=True)
    for domain, task, seed in TASKS:
        golden = run_child(domain, task, seed, BASELINE_ENV)
        default = run_child(domain, task, seed, {})
        for key in ("final_qpos", "final_qvel"):
            assert golden[key] == default[key], f"{domain}: {key} depends on NumPy's dispatch"
        assert golden["observations"][-1] == golden["final_observation"], domain
        golden["rewards_numpy_default"] = default["rewards"]
        differing = sum(a != b for a, b in zip(golden["rewards"], default["rewards"]))
        path = os.path.join(out_dir, f"{domain}-{task}.json")
        with open(path, "w") as f:
            json.dump(golden, f, separators=(",", ":"))
            f.write("\n")
        print(f"{path}: {len(golden['rewards'])} rewards, "
              f"{differing} differ under NumPy's default dispatch")


if __name__ == "__main__":
    main()
