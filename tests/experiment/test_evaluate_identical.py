"""The evaluation's fast paths change no result: every attempt's IoUs are bit-for-bit those of the plain episode
loop (a ``DoughEnv`` without rendering, the source made by ``sources.make_source``), with GIFs written from the
observations' display frames, pi_random's pool loaded once per worker, and the pool's longest-first schedule."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_dough.envs.dough_env import DoughEnv
from lerobot_dough.envs.episode import EnvWorld, run_episode
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate
from lerobot_dough.reward.goals import draw_goal_line
from lerobot_dough.sources.factory import SourceSpec, make_source
from lerobot_dough.utils.errors import DoughUserError

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "policies"))
from iql_data import SMALL, dent_dataset, encoder_file

SEED = 10_000
REPO = "test/dent"


@pytest.fixture(scope="module")
def dent_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dent_dataset(tmp_path_factory.mktemp("dent") / "ds", repo_id=REPO)


@pytest.fixture(scope="module")
def tiny_iql(dent_root: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real IQL checkpoint, trained a few steps (its actions only need to be the same in both loops)."""
    from lerobot_dough.policies.iql import IQLConfig
    from lerobot_dough.training.data import FastDatasetConfig
    from lerobot_dough.training.fast_train import FastTrainConfig, train

    tmp = tmp_path_factory.mktemp("iql")
    ckpt = train(
        FastTrainConfig(
            dataset=FastDatasetConfig(repo_id=REPO, root=str(dent_root)),
            policy=IQLConfig(
                device="cpu",
                pretrained_encoder_path=str(encoder_file(tmp / "enc.safetensors")),
                freeze_encoder=True,
                **SMALL,
            ),
            output_dir=str(tmp / "run"),
            steps=20,
            batch_size=8,
            log_freq=10,
            eval_freq=0,
        )
    )
    return Path(ckpt) / "pretrained_model"


def _plain_ious(entry: str, task: str, seed: int, random_source: tuple[str, str]) -> list[float]:
    """The attempt as the episode loop runs it with nothing around it (no render mode, no caches)."""
    source = make_source(SourceSpec.parse(entry), random_source, seed=seed)
    env = DoughEnv(task=task, action_mode="absolute", render_mode=None, fidelity="fast")
    world = EnvWorld(env)
    episode = run_episode(world, source, world.reset(seed=seed), max_steps=env.episode_length)
    return list(episode.ious)


def test_render_hands_out_the_observed_frame() -> None:
    """render() is the frame the observation was made from: the same pixels as drawing the scene again, and the
    observations the same as an env that never renders."""
    watched = DoughEnv(task="cut", render_mode="rgb_array", fidelity="fast")
    blind = DoughEnv(task="cut", render_mode=None, fidelity="fast")
    obs_w, _ = watched.reset(seed=3)
    obs_b, _ = blind.reset(seed=3)
    for action in EVAL_TASKS["cut"].script[:3]:
        frame = watched.render()
        np.testing.assert_array_equal(frame, draw_goal_line(watched.cell.render_display(), watched.goal))
        np.testing.assert_array_equal(obs_w["pixels"], obs_b["pixels"])
        obs_w, r_w, *_ = watched.step(np.asarray(action, np.float32))
        obs_b, r_b, *_ = blind.step(np.asarray(action, np.float32))
        assert r_w == r_b
    np.testing.assert_array_equal(obs_w["pixels"], obs_b["pixels"])


def test_every_attempt_as_the_plain_loop_gives_it(dent_root: Path, tiny_iql: Path, tmp_path: Path) -> None:
    entries = ["random_s0=random", "random_s1=random", "scripted=scripted", f"iql={tiny_iql}",
               "oracle=oracle:budget=4x2x1"]  # fmt: skip
    tasks = ["dent", "cut"]
    cfg = EvaluateConfig(
        policies=entries,
        tasks=tasks,
        n_attempts=2,
        random_repo_id=REPO,
        random_root=str(dent_root),
        output_dir=tmp_path / "eval",
        workers=1,
        fidelity="fast",
        seed=SEED,
        gifs="first_seed",
    )
    results = evaluate(cfg)
    assert len(results) == len(entries) * len(tasks) * 2
    random_source = (REPO, str(dent_root))
    for r in results:
        seed = SEED + 1000 * r.attempt + tasks.index(r.task)
        entry = next(e for e in entries if e.startswith(r.policy + "="))
        assert list(r.ious) == _plain_ious(entry, r.task, seed, random_source), (r.policy, r.task, r.attempt)
    # first_seed: one GIF policy per report group (random_s0, not random_s1), every task and attempt
    gifs = sorted(p.name for p in (tmp_path / "eval" / "gifs").iterdir())
    expected = {
        f"{n}__{t}__{a}.gif"
        for n in ("random_s0", "scripted", "iql", "oracle")
        for t in tasks
        for a in (0, 1)
    }
    assert set(gifs) == expected
    # two pi_random entries still draw different actions (their own streams, from the one cached pool)
    by = {(r.policy, r.task, r.attempt): r.ious for r in results}
    assert any(by[("random_s0", t, a)] != by[("random_s1", t, a)] for t in tasks for a in (0, 1))


def test_two_workers_longest_first_keep_the_results_and_their_order(tmp_path: Path) -> None:
    entries = ["scripted=scripted", "oracle=oracle:budget=4x1x1"]
    base = {"policies": entries, "tasks": ["push", "snail"], "n_attempts": 1, "fidelity": "fast", "seed": SEED,
            "gifs": "none"}  # fmt: skip
    one = evaluate(EvaluateConfig(**base, output_dir=tmp_path / "one", workers=1))
    two = evaluate(EvaluateConfig(**base, output_dir=tmp_path / "two", workers=2))
    assert [(r.policy, r.task, r.attempt, r.ious) for r in one] == [
        (r.policy, r.task, r.attempt, r.ious) for r in two
    ]


def test_unknown_gifs_choice_is_named(tmp_path: Path) -> None:
    with pytest.raises(DoughUserError, match="gifs must be one of"):
        evaluate(EvaluateConfig(policies=["scripted=scripted"], gifs="some", output_dir=tmp_path))


def test_gifs_flag_of_the_console_script_writes_the_first_seed_only(tmp_path: Path) -> None:
    """``lerobot-dough evaluate --gifs=first_seed`` as docs/experiment.md gives it: one GIF row per report group."""
    import subprocess

    dough = str(Path(sys.executable).parent / "lerobot-dough")
    args = ["evaluate", "--policies=[scripted_s0=scripted, scripted_s1=scripted]", "--tasks=[dent]",
            "--n_attempts=1", "--fidelity=fast", "--workers=1", "--gifs=first_seed", f"--output_dir={tmp_path}"]  # fmt: skip
    proc = subprocess.run([dough, *args], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "gifs").iterdir()) == ["scripted_s0__dent__0.gif"]
    assert (tmp_path / "attempts.csv").read_text().count("scripted_s1,dent") == 1
