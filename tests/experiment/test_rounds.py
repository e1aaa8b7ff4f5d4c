"""Correction rounds in the simulator: the policy proposes, the scripted player or the oracle corrects; the
executed actions are recorded with their real outcomes and joined to D_src as a new dataset."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.constants import (
    ACTION,
    CORRECTION,
    DISPLAY_IMAGE_HW,
    OBS_STATE,
    PROPOSAL_RING_PX,
    REWARD,
    SOURCE,
    SOURCE_CODES,
)
from lerobot_dough.dataset.practice import practice_start
from lerobot_dough.dataset.recorder import DoughRecorder
from lerobot_dough.envs.episode import Observation, recording, run_episode
from lerobot_dough.experiment.rounds import (
    INTERVENTION,
    ROUND_FILE,
    AcceptanceRule,
    CorrectConfig,
    OracleCorrector,
    PracticeWorld,
    aggregate_round,
    agrees,
    intervention_flags,
    play_round,
    round_rng,
    run_round,
)
from lerobot_dough.reward import dough_mask, relief_from_mask
from lerobot_dough.sources.player import ScriptedPlayer
from lerobot_dough.utils.errors import DoughUserError

FIDELITY = "fast"


class Offset:
    """A policy stand-in: the gripper's own state moved by a fixed step (a proposal the player mostly corrects;
    every other one is exactly the state, a 'hold' the player may accept)."""

    name = "offset"

    def __init__(self) -> None:
        self.calls = 0

    def reset(self) -> None:
        pass

    def act(self, observation: Observation) -> np.ndarray:
        self.calls += 1
        action = np.asarray(observation.state, dtype=np.float32).copy()
        action[0] = np.clip(action[0] + 0.2, 0.0, 1.0)
        return action

    def close(self) -> None:
        pass


def _dsrc(root: Path, episodes: int = 2) -> Path:
    """A tiny D_src: the scripted player's practice episodes (seeds of their own)."""
    world = PracticeWorld(FIDELITY)
    with DoughRecorder.create("local/dsrc", root, use_videos=False) as rec:
        for p in range(episodes):
            rng = np.random.default_rng([99, p])
            start = practice_start(p, rng)
            first = world.reset(start, seed=int(rng.integers(2**31)))
            rec.start_episode(start.task.goal_name, first.goal, "scripted", initial_iou=first.iou, session=p)
            ep = run_episode(world, ScriptedPlayer(rng, 3), first, max_steps=3, on_step=recording(rec))
            rec.end_episode(ep.last.image, ep.last.state, ep.last.iou)
    return root


@pytest.fixture(scope="module")
def dsrc(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _dsrc(tmp_path_factory.mktemp("dsrc") / "dsrc")


def _frames(root: Path, repo: str):
    from lerobot.datasets import LeRobotDataset

    return LeRobotDataset(repo, root=root).hf_dataset.with_format("numpy")


def test_agreement_rule() -> None:
    """The player accepts what looks like its own action on the game's display: the same orientation and grip
    phase, each fingertip and the height within the proposal ring's radius; anything else is corrected."""
    rule = AcceptanceRule()
    assert rule.radius_x == pytest.approx(PROPOSAL_RING_PX / DISPLAY_IMAGE_HW[1])
    assert rule.radius_y == pytest.approx(PROPOSAL_RING_PX / DISPLAY_IMAGE_HW[0])
    current = np.array([0.4, 0.3, 0.0, 0.3])
    own = np.array([0.5, 0.5, 0.0, 0.3])  # move, holding the opening
    assert agrees(
        own, own + np.array([0.01, -0.02, 0, 0.02]), current, rule
    )  # a small offset, the same phase
    assert agrees(own, own + np.array([0.0, 0.025, 0, 0]), current, rule)  # 12 px lower on a 480 px display
    assert not agrees(own, own + np.array([0.03, 0, 0, 0]), current, rule)  # 19 px to the side: another place
    assert not agrees(own, own + np.array([0.0, -0.04, 0, 0]), current, rule)  # another height
    assert not agrees(own, own + np.array([0.0, 0, 1.0, 0]), current, rule)  # another orientation
    assert not agrees(own, own + np.array([0.0, 0, 0, 0.3]), current, rule)  # it opens where the player holds
    closing = np.array([0.5, 0.7, 0.0, 0.0])  # the player closes on the dough (d 0.3 -> 0)
    assert agrees(closing, closing + np.array([0.005, 0, 0, 0.05]), current, rule)
    assert not agrees(closing, closing + np.array([0.0, 0, 0, 0.3]), current, rule)  # it holds: no grip
    # The offset of x and of the opening add up at a fingertip: each alone is accepted, together they are not.
    assert agrees(own, own + np.array([0.015, 0, 0, 0]), current, rule)
    assert agrees(own, own + np.array([0.0, 0, 0, 0.09]), current, rule)
    assert not agrees(own, own + np.array([0.015, 0, 0, 0.09]), current, rule)
    # The radius is a setting: a wider "same place" accepts the 19 px offset.
    assert agrees(own, own + np.array([0.03, 0, 0, 0]), current, AcceptanceRule(same_place_px=30))
    with pytest.raises(ValueError, match="same_place_px"):
        AcceptanceRule(same_place_px=0)


def test_the_game_draws_the_proposal_ring_the_rule_judges_by() -> None:
    game_js = Path(__file__).parents[2] / "lerobot_dough/teleoperators/dough_game/static/game.js"
    (radius,) = re.findall(r"arc\(x \* W, y \* H, (\d+),", game_js.read_text())
    assert int(radius) == PROPOSAL_RING_PX


def test_oracle_accepts_an_equally_good_proposal_and_corrects_a_destructive_one() -> None:
    """The oracle judges by outcome: a proposal that ends (with the rest of its plan) as well as its plan is
    accepted though it differs from its action; a cut through the middle of the dough is corrected."""
    world = PracticeWorld(FIDELITY)
    rng = np.random.default_rng([7, 4])
    start = practice_start(4, rng)  # smooth: the dough already overlaps the goal, a cut costs IoU
    assert start.task.task_id == "smooth"
    first = world.reset(start, seed=int(rng.integers(2**31)))
    corrector = OracleCorrector("oracle:budget=6x2x1")
    own = corrector.oracle.act(first)
    corrector.oracle.reset()
    equal = np.asarray(own, dtype=np.float32).copy()
    equal[3] = np.float32(equal[3] + 1e-3) if equal[3] < 0.5 else np.float32(equal[3] - 1e-3)
    assert not np.array_equal(equal, own)
    assert corrector.correct(first, equal) is None
    relief = relief_from_mask(dough_mask(first.image))
    centre = (np.average(np.arange(len(relief)), weights=relief) + 0.5) / len(relief)
    cut = np.array([centre, 0.74, 0.0, 0.0], dtype=np.float32)
    correction = corrector.correct(first, cut)
    assert correction is not None and not np.array_equal(correction, cut)


def test_player_round_records_executed_actions_with_their_outcomes(tmp_path: Path) -> None:
    """Each frame's action is what ran; replaying the executed actions from the same start reproduces the
    recorded next states and rewards; the flags say where the player overrode the proposal."""
    proposer = Offset()
    with DoughRecorder.create("local/round", tmp_path / "round", use_videos=False) as rec:
        stats = play_round(proposer, "player", rec, episodes=2, seed=3, fidelity=FIDELITY)
    frames = _frames(tmp_path / "round", "local/round")
    assert stats.episodes == 2 and stats.proposals == proposer.calls == len(frames) - 2
    flags = intervention_flags(frames)
    done = np.asarray(frames["next.done"]).reshape(-1).astype(bool)
    assert stats.corrections == int(flags[~done].sum()) and 0 < stats.corrections <= stats.proposals
    assert set(np.asarray(frames[SOURCE]).reshape(-1)) == {SOURCE_CODES["correction"]}
    episodes = np.asarray(frames["episode_index"]).reshape(-1)
    actions, states = np.stack(frames[ACTION]), np.stack(frames[OBS_STATE])
    rewards = np.asarray(frames[REWARD]).reshape(-1)
    for e in range(2):
        rows = np.flatnonzero(episodes == e)
        rng = round_rng(3, 1, e)
        start = practice_start(e, rng)
        world = PracticeWorld(FIDELITY)
        world.reset(start, seed=int(rng.integers(2**31)))
        for i, row in enumerate(rows[:-1]):
            after = world.step(actions[row])
            np.testing.assert_allclose(after.observation.state, states[rows[i + 1]], atol=1e-5)
            assert after.observation.iou == pytest.approx(float(rewards[row]), abs=1e-5)
            proposal = states[row].copy()
            proposal[0] = np.clip(proposal[0] + 0.2, 0, 1)
            # Accepted: the executed action is the proposal; corrected: it is the player's own, another one.
            assert np.allclose(actions[row], proposal, atol=1e-5) != bool(flags[row])


def test_a_round_replays_identically_from_its_seed(tmp_path: Path) -> None:
    """The same proposer, seed and round give the same frames (start states, executed actions, flags), so a
    resumed or repeated experiment plays the same round; another round index draws other start states."""

    def play(name: str, round_index: int) -> dict:
        with DoughRecorder.create(f"local/{name}", tmp_path / name, use_videos=False) as rec:
            play_round(
                Offset(), "player", rec, episodes=2, seed=7, round_index=round_index, fidelity=FIDELITY
            )
        frames = _frames(tmp_path / name, f"local/{name}")
        return {k: np.stack(frames[k]) for k in (OBS_STATE, ACTION, CORRECTION)}

    first, again, other = play("a", 1), play("b", 1), play("c", 2)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])
    assert not np.array_equal(first[OBS_STATE][0], other[OBS_STATE][0])


def test_oracle_round_is_labelled_as_peeking(tmp_path: Path) -> None:
    with DoughRecorder.create("local/oround", tmp_path / "o", use_videos=False) as rec:
        stats = play_round(Offset(), "oracle", rec, episodes=1, seed=5, fidelity=FIDELITY)
    assert stats.peeks and stats.corrector == "oracle" and stats.proposals > 0
    sidecar = (tmp_path / "o" / "meta" / "dough_episodes.jsonl").read_text().splitlines()
    meta = json.loads(sidecar[0])["meta"]
    assert meta["corrector"] == "oracle" and meta["corrector_peeks"] is True


def test_aggregation_makes_a_new_dataset_with_intervention_and_refuses_an_existing_one(
    dsrc: Path, tmp_path: Path
) -> None:
    before = sorted(p.relative_to(dsrc) for p in dsrc.rglob("*"))
    with DoughRecorder.create("local/round", tmp_path / "round", use_videos=False) as rec:
        play_round(Offset(), "player", rec, episodes=1, seed=4, fidelity=FIDELITY)
    out = tmp_path / "joined"
    build = tmp_path / ".build"
    build.mkdir()
    aggregate_round(("local/dsrc", dsrc), [("local/round", tmp_path / "round")], ("local/joined", out), build)
    frames = _frames(out, "local/joined")
    src, rnd = _frames(dsrc, "local/dsrc"), _frames(tmp_path / "round", "local/round")
    assert len(frames) == len(src) + len(rnd)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"][INTERVENTION] == {"dtype": "bool", "shape": [1], "names": None}
    np.testing.assert_array_equal(
        np.asarray(frames[INTERVENTION]).reshape(-1), np.asarray(frames[CORRECTION]).reshape(-1)
    )
    assert json.loads((out / ROUND_FILE).read_text())["added_episodes"] == 1
    assert sorted(p.relative_to(dsrc) for p in dsrc.rglob("*")) == before  # D_src untouched
    with pytest.raises(DoughUserError, match="already exists"):
        aggregate_round(("local/dsrc", dsrc), [("local/round", tmp_path / "round")], ("local/j", out), build)


def test_run_round_refuses_an_existing_output_and_the_source_itself(dsrc: Path, tmp_path: Path) -> None:
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("user data")
    cfg = CorrectConfig(source_root=str(dsrc), output_root=str(tmp_path / "taken"), policy_path="x")
    with pytest.raises(DoughUserError, match="already exists"):
        run_round(cfg, proposer=Offset())
    assert (tmp_path / "taken" / "keep.txt").read_text() == "user data"
    with pytest.raises(DoughUserError, match="differ"):
        run_round(CorrectConfig(source_root=str(dsrc), output_root=str(dsrc), policy_path="x"))


@pytest.fixture(scope="module")
def tiny_policy(dsrc: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An untrained tiny IQL checkpoint on D_src's features (what proposes does not matter here)."""
    import torch
    from lerobot.datasets import LeRobotDatasetMetadata
    from lerobot.policies.factory import make_policy, make_pre_post_processors

    from lerobot_dough.policies.iql.configuration_iql import IQLConfig

    meta = LeRobotDatasetMetadata("local/dsrc", root=dsrc)
    cfg = IQLConfig(device="cpu", hidden_dims=(32, 32), encoder_channels=(8, 8, 16, 16), goal_hidden_dim=16)
    torch.manual_seed(0)
    policy = make_policy(cfg, ds_meta=meta)
    pre, post = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    path = tmp_path_factory.mktemp("policy") / "pretrained_model"
    for part in (policy, pre, post):
        part.save_pretrained(path)
    return path


def _dough(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1")
    env["HF_LEROBOT_HOME"] = str(cwd / "home")
    exe = str(Path(sys.executable).parent / "lerobot-dough")
    return subprocess.run([exe, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def _documented(heading: str) -> list[str]:
    """The one command of the first ``bash`` block after ``heading`` in docs/rounds.md, as a shell splits it."""
    text = (Path(__file__).parents[2] / "docs" / "rounds.md").read_text()
    section = text[text.index(heading) :]
    begin = section.index("```bash\n") + len("```bash\n")
    (line,) = [x for x in section[begin : section.index("```", begin)].replace("\\\n", " ").splitlines() if x]
    return shlex.split(line)


@pytest.mark.slow
def test_documented_rounds_commands_run_a_round_and_join_a_played_one(
    dsrc: Path, tiny_policy: Path, tmp_path: Path
) -> None:
    """docs/rounds.md's commands, the real console script: a simulated round from a checkpoint, then a played
    correction dataset joined to D_src. The played dataset is recorded here by the recorder and the correction
    source the game uses (the game's own recording is tested in tests/teleoperators)."""
    shutil.copytree(dsrc, tmp_path / "outputs/data/dough_src")
    shutil.copytree(tiny_policy, tmp_path / "outputs/train/iql_fast/checkpoints/last/pretrained_model")
    simulated = _documented("## A simulated round")
    assert simulated[:2] == ["lerobot-dough", "correct"]
    small = [a for a in simulated[1:] if not a.startswith("--episodes")] + [
        "--episodes=2",
        f"--fidelity={FIDELITY}",
        "--acceptance.same_place_px=20",  # docs/rounds.md, "When a proposal is accepted"
    ]
    proc = _dough(small, tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "corrected" in proc.stdout and "new dataset" in proc.stdout
    joined = tmp_path / "outputs/data/dough_src_r1"
    summary = json.loads((joined / ROUND_FILE).read_text())
    assert summary["episodes"] == 2 and summary["added_episodes"] == 2 and 0 <= summary["share"] <= 1
    assert summary["acceptance"] == {"same_place_px": 20.0, "oracle_epsilon": 0.01}
    frames = _frames(joined, "local/dough_src_r1")
    assert len(frames) == len(_frames(dsrc, "local/dsrc")) + summary["frames"]
    assert int(np.asarray(frames[INTERVENTION]).sum()) == summary["corrections"]
    again = _dough(small, tmp_path)
    assert again.returncode == 2 and "already exists" in again.stderr and "Traceback" not in again.stderr

    played = tmp_path / "outputs/data/round1_human"
    with DoughRecorder.create("local/round1_human", played, use_videos=False) as rec:
        stats = play_round(Offset(), "player", rec, episodes=1, seed=8, fidelity=FIDELITY)
    join = _documented("2. Join the played episodes")
    proc = _dough(join[1:], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    human = json.loads((tmp_path / "outputs/data/dough_src_h1" / ROUND_FILE).read_text())
    assert human["corrector"] == "human" and human["added_episodes"] == 1
    assert (human["proposals"], human["corrections"]) == (stats.proposals, stats.corrections)
