"""d3rlpy's IQL on an exported transition file; runs inside .venv-bench (see benchmarks/setup_d3rlpy.sh).

Prints one JSON line: {"steps_per_s": ..., "window_steps_per_s": [...], "return": ...}; the window rates are
timed every ``--window`` steps inside ``fit`` (a step callback), like our trainer's log windows.

Same sizes as our IQL: [256, 256] MLPs for actor, twin Q and V, batch 64, Adam 3e-4, expectile/weight_temp/tau
as given, observations standardised, actions min-max scaled to [-1, 1] (like LeRobot's normaliser in front of
our tanh-Gaussian actor). ``--critic-layer-norm`` puts a LayerNorm after every hidden layer of Q and V, as our
``critic_layer_norm`` does (d3rlpy places it after the ReLU, ours before: the same operations).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

import d3rlpy
import numpy as np


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--data", required=True)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--warmup", type=int, default=50)
    p.add_argument("--window", type=int, default=200)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--expectile", type=float, default=0.9)
    p.add_argument("--beta", type=float, default=5.0)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--device", default="cpu")
    p.add_argument("--eval-episodes", type=int, default=0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--critic-layer-norm", action="store_true", help="LayerNorm in Q and V (not the actor)")
    a = p.parse_args()
    d3rlpy.seed(a.seed)
    data = np.load(a.data)
    dataset = d3rlpy.dataset.MDPDataset(
        observations=data["observations"],
        actions=data["actions"],
        rewards=data["rewards"],
        terminals=data["terminals"],
        timeouts=data["timeouts"],
    )
    enc = d3rlpy.models.VectorEncoderFactory([256, 256])
    critic_enc = d3rlpy.models.VectorEncoderFactory([256, 256], use_layer_norm=a.critic_layer_norm)
    algo = d3rlpy.algos.IQLConfig(
        batch_size=a.batch,
        gamma=a.gamma,
        tau=a.tau,
        expectile=a.expectile,
        weight_temp=a.beta,
        max_weight=100.0,
        actor_learning_rate=3e-4,
        critic_learning_rate=3e-4,
        actor_encoder_factory=enc,
        critic_encoder_factory=critic_enc,
        value_encoder_factory=critic_enc,
        observation_scaler=d3rlpy.preprocessing.StandardObservationScaler(),
        action_scaler=d3rlpy.preprocessing.MinMaxActionScaler(
            minimum=data["action_low"], maximum=data["action_high"]
        ),
    ).create(device="cuda:0" if a.device == "cuda" else False)
    fit = {
        "show_progress": False,
        "logger_adapter": d3rlpy.logging.NoopAdapterFactory(),
        "save_interval": 10**9,
    }
    algo.fit(dataset, n_steps=a.warmup, n_steps_per_epoch=a.warmup, **fit)
    marks = [time.perf_counter()]

    def mark(_algo: object, _epoch: int, step: int) -> None:
        if step % a.window == 0:
            marks.append(time.perf_counter())

    algo.fit(dataset, n_steps=a.steps, n_steps_per_epoch=a.steps, callback=mark, **fit)
    steps_per_s = a.steps / (time.perf_counter() - marks[0])
    windows = [a.window / (t1 - t0) for t0, t1 in itertools.pairwise(marks)]
    ret = None
    if a.eval_episodes:
        import gymnasium as gym

        env = gym.make("Pendulum-v1")
        total = 0.0
        for ep in range(a.eval_episodes):
            obs, _ = env.reset(seed=10_000 + ep)
            done = False
            while not done:
                action = algo.predict(obs[None].astype(np.float32))[0]
                obs, r, term, trunc, _ = env.step(action)
                total += float(r)
                done = term or trunc
        ret = total / a.eval_episodes
    print(json.dumps({"steps_per_s": steps_per_s, "window_steps_per_s": windows, "return": ret}))


if __name__ == "__main__":
    main()
