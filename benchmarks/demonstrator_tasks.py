"""What the collection's demonstrator does from the 8 evaluation tasks' start states, per warm-up setting.

    python benchmarks/demonstrator_tasks.py [--players 3] [--fidelity fast]

A policy trained on scripted demonstrations can at best do what the demonstrations show, so this measures the
demonstrator itself on each task's exact start state and horizon (Table 6.2), with the per-player profiles of
the collection (``PlayerProfile.sample``), next to the task's reference script (the ceiling of the report):

- ``warm-up 6-21``: the profiles as sampled for the thesis game's 100-action goals: a player first hovers over
  a goal the dough does not touch for 6-21 moves (as people do after a goal switch);
- ``warm-up capped``: ``PlayerProfile.sample(rng, step_limit=10)``, the study collection's 10-action episodes;
- ``no warm-up``: the practice episodes' player (collect ``--practice_episodes``) who always lifts the gripper
  to the travel height first;
- ``no warm-up, shortcut``: the same player coming straight down when the gripper already hangs over the spot
  (``PlayerProfile.shortcuts``; half of the collection's players).

Columns: the IoU improvement of the last state and of the best state over the horizon (the player may press
"Next goal" earlier: the state then stays), mean over ``--players`` profiles. It takes about a minute.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from lerobot_dough.dataset.demonstrator import PlayerProfile, ScriptedDemonstrator
from lerobot_dough.envs.dough_env import DoughEnv, scripted_rollout
from lerobot_dough.envs.tasks import EVAL_TASKS

SETTINGS = ("warm-up 6-21", "warm-up capped", "no warm-up", "no warm-up, shortcut")


def profile_for(setting: str, rng: np.random.Generator) -> PlayerProfile:
    shortcuts = setting.endswith("shortcut")
    if setting == "warm-up 6-21":
        return dataclasses.replace(PlayerProfile.sample(rng), shortcuts=False)
    profile = dataclasses.replace(PlayerProfile.sample(rng, step_limit=10), shortcuts=shortcuts)
    return profile if setting == "warm-up capped" else dataclasses.replace(profile, warmup_moves=0)


def play(task_id: str, setting: str, player: int, fidelity: str) -> tuple[float, float]:
    """(last-state, best-state) IoU improvement of one player on one task."""
    spec = EVAL_TASKS[task_id]
    env = DoughEnv(task=task_id, action_mode="absolute", render_mode=None, fidelity=fidelity)
    try:
        obs, info = env.reset(seed=1_000_000 + player)
        rng = np.random.default_rng(player)
        demo = ScriptedDemonstrator(profile_for(setting, rng), rng)
        demo.reset()
        ious = [info["iou"]]
        for _ in range(spec.horizon):
            action = demo.next_action(obs["pixels"], obs["environment_state"], obs["agent_pos"]).action
            obs, _, _, _, info = env.step(np.asarray(action, np.float32))
            ious.append(info["iou"])
            if demo.wants_next_goal(info["iou"]):
                break
    finally:
        env.close()
    return ious[-1] - ious[0], max(ious) - ious[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--players", type=int, default=3, help="player profiles per task and setting")
    parser.add_argument("--fidelity", default="fast", help="simulator fidelity (the study evaluates at fast)")
    args = parser.parse_args()
    t0 = time.perf_counter()
    rows: dict[str, list[tuple[float, float]]] = {}
    for task_id in EVAL_TASKS:
        ious = scripted_rollout(task_id, seed=1_000_000, fidelity=args.fidelity)
        rows.setdefault("reference script", []).append((ious[-1] - ious[0], ious.max() - ious[0]))
        for setting in SETTINGS:
            runs = np.array([play(task_id, setting, p, args.fidelity) for p in range(args.players)])
            rows.setdefault(setting, []).append((float(runs[:, 0].mean()), float(runs[:, 1].mean())))
    print(
        f"IoU improvement from the tasks' start states ({args.players} players, fidelity {args.fidelity})\n"
    )
    header = " | ".join(EVAL_TASKS)
    print(f"| player | {header} | sum last | sum best |")
    print("|---" * (len(EVAL_TASKS) + 3) + "|")
    for name, values in rows.items():
        cells = " | ".join(f"{last:+.3f} / {best:+.3f}" for last, best in values)
        last, best = (sum(v[i] for v in values) for i in (0, 1))
        print(f"| {name} | {cells} | {last:+.3f} | {best:+.3f} |")
    print("\ncells: last-state / best-state improvement")
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
