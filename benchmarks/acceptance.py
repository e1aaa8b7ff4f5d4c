"""A correction round's proposals under the acceptance rule (``experiment.rounds.AcceptanceRule``) and under the
rule it replaced, side by side (docs/rounds.md, "What the rule changes, measured").

    python benchmarks/acceptance.py --policy_path=OUT/train/iql_src_s0/checkpoints/last/pretrained_model
    python benchmarks/acceptance.py --policy_path=... --corrector=oracle   # slow: the oracle plans every step

The round is played with the current rule (``rounds.play_round``, the experiment's start states and seeds);
each decision logs the corrector's own action, the proposal and, on a copy of the simulator, the IoU after
either. The old rule (the player: x, y, d each within ``max(tolerance, 2 * click_noise)``, gamma equal; the
oracle: within 0.02) is judged on the same proposals. Printed: corrected shares overall and per task, the
IoU after an accepted proposal minus after the corrector's own action, and how much a second draw of the
player's click noise changes the IoU after its own action (the scale of ``oracle_epsilon``).
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from lerobot_dough.dataset.recorder import DoughRecorder
from lerobot_dough.envs.episode import Observation
from lerobot_dough.experiment import rounds
from lerobot_dough.sources.checkpoint import Checkpoint


def _old_agrees(own: np.ndarray, proposal: np.ndarray, tolerance: float) -> bool:
    own, proposal = np.asarray(own, np.float64), np.asarray(proposal, np.float64)
    same = round(own[2]) == round(proposal[2])
    return bool(same and np.all(np.abs(own[[0, 1, 3]] - proposal[[0, 1, 3]]) <= tolerance + 1e-9))


class _Logged:
    """A corrector that logs every decision (the world's copy scores the actions)."""

    def __init__(self, inner, scratch: rounds.PracticeWorld, log: list[dict], task: str, rng) -> None:
        self.inner, self.scratch, self.log, self.task, self.rng = inner, scratch, log, task, rng
        self.peeks = inner.peeks

    def reset(self) -> None:
        self.inner.reset()

    def close(self) -> None:
        self.inner.close()

    def _after(self, obs: Observation, action: np.ndarray) -> float:
        assert obs.simulator is not None
        self.scratch.sim.cell.restore(obs.simulator.snapshot())
        self.scratch.sim.set_goal(obs.goal)
        return float(self.scratch.step(np.asarray(action, np.float64)).observation.iou)

    def correct(self, obs: Observation, proposal: np.ndarray) -> np.ndarray | None:
        decision = self.inner.correct(obs, proposal)
        own = np.asarray(self.inner.last_own, np.float64)
        if isinstance(self.inner, rounds.PlayerCorrector):
            profile = self.inner.player.demonstrator.profile
            old_tol, noise = max(profile.tolerance, 2 * profile.click_noise), profile.click_noise
        else:
            old_tol, noise = 0.02, 0.0
        again = own.copy()
        again[:2] = np.clip(again[:2] + self.rng.normal(0.0, noise, 2), 0.0, 1.0)
        self.log.append(
            {
                "task": self.task,
                "accepted": decision is None,
                "old_accepted": _old_agrees(own, proposal, old_tol),
                "iou_own": self._after(obs, own),
                "iou_proposal": self._after(obs, proposal),
                "iou_own_again": self._after(obs, again),
            }
        )
        return decision


def _row(name: str, rows: list[dict]) -> str:
    n = len(rows)
    new = sum(not r["accepted"] for r in rows)
    old = sum(not r["old_accepted"] for r in rows)
    return f"| {name} | {n} | {old} ({100 * old / n:.1f} %) | {new} ({100 * new / n:.1f} %) |"


def _consequence(rows: list[dict], key: str) -> str:
    gains = np.array([r["iou_proposal"] - r["iou_own"] for r in rows if r[key]])
    if not len(gains):
        return "none accepted"
    return f"{len(gains)} accepted, mean {gains.mean():+.4f}, min {gains.min():+.3f}, < -0.02: {(gains < -0.02).sum()}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy_path", required=True)
    ap.add_argument("--corrector", default="player", choices=rounds.CORRECTORS)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fidelity", default="fast")
    args = ap.parse_args()
    torch.set_num_threads(1)

    log: list[dict] = []
    scratch = rounds.PracticeWorld(args.fidelity)
    noise_rng = np.random.default_rng(12345)
    made = rounds.make_corrector
    episode = [0]

    def logged(name, rng, max_steps=None, oracle="oracle", rule=None):
        from lerobot_dough.dataset.practice import practice_start

        task = practice_start(episode[0], rounds.round_rng(args.seed, 1, episode[0])).task.task_id
        episode[0] += 1
        return _Logged(made(name, rng, max_steps, oracle, rule), scratch, log, task, noise_rng)

    rounds.make_corrector = logged  # play_round builds each episode's corrector through it
    folder = Path(tempfile.mkdtemp())
    start = time.perf_counter()
    try:
        with DoughRecorder.create("local/acceptance", folder / "round", use_videos=False) as rec:
            rounds.play_round(
                Checkpoint(args.policy_path, name="policy"),
                args.corrector,
                rec,
                episodes=args.episodes,
                seed=args.seed,
                fidelity=args.fidelity,
            )
    finally:
        rounds.make_corrector = made
        shutil.rmtree(folder)
    wall = time.perf_counter() - start

    print(f"{args.corrector}: {len(log)} proposals, {wall:.0f} s, rule {rounds.AcceptanceRule()}")
    print("\n| task | proposals | corrected, old rule | corrected, this rule |\n|---|---|---|---|")
    for task in dict.fromkeys(r["task"] for r in log):
        print(_row(task, [r for r in log if r["task"] == task]))
    print(_row("all", log))
    print("\nIoU after an accepted proposal minus after the corrector's own action:")
    print(f"  old rule:  {_consequence(log, 'old_accepted')}")
    print(f"  this rule: {_consequence(log, 'accepted')}")
    spread = np.abs([r["iou_own_again"] - r["iou_own"] for r in log])
    print(
        f"|IoU change| of a second click-noise draw on the own action: mean {spread.mean():.4f}, "
        f"90th percentile {np.percentile(spread, 90):.4f}"
    )


if __name__ == "__main__":
    main()
