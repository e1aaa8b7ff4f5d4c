"""``lerobot-dough label``: data recorded with LeRobot's own tools becomes trainable.

The way a user goes: LeRobot's stock ``lerobot-record`` (a scripted teleoperator drives ``dough_sim``; video, as
recorded by default) -> ``lerobot-dough label`` -> ``lerobot-dough train`` -> ``lerobot-eval`` on the dough env,
each the console script in a subprocess. Then what a user gets wrong: an existing output, no goal, an unknown
goal, training the stock dataset directly, a pre-trained encoder of another width.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from lerobot.datasets import LeRobotDataset

from lerobot_dough.constants import (
    ACTION,
    ACTION_NAMES,
    DONE,
    GOAL_WIDTH,
    OBS_GOAL,
    OBS_IMAGE,
    OBS_IOU,
    OBS_STATE,
    POLICY_IMAGE_SIZE,
    REWARD,
    SOURCE,
    SOURCE_CODES,
    STATE_NAMES,
)
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.envs.tasks import EVAL_TASKS
from lerobot_dough.reward import compute_reward, make_goal
from lerobot_dough.robots.features import CAMERA_KEY, policy_image
from lerobot_dough.scripts.cli import main as cli

BIN = Path(sys.executable).parent
ROBOTS = Path(__file__).parents[1] / "robots"
STOCK_REPO = "local/dough_stock"
LABELLED_REPO = "local/dough_stock_labelled"
#: What lerobot-record names our robots' camera column.
STOCK_IMAGE = f"observation.images.{CAMERA_KEY}"
#: A task string as people type it for --dataset.single_task: it names no goal.
FREE_TEXT_TASK = "Shape the dough"


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1"}


def _run(args: list[str], cwd: Path, expect: int = 0, **env: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [str(a) for a in args], cwd=cwd, env={**_env(), **env}, capture_output=True, text=True, timeout=400
    )
    assert proc.returncode == expect, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if "error:" in line]


@pytest.fixture(scope="module")
def stock(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two short episodes from LeRobot's stock record loop on dough_sim, stored as video (its default)."""
    tmp = tmp_path_factory.mktemp("stock")
    root = tmp / "dough_stock"
    _run(
        [
            sys.executable,
            ROBOTS / "stock_record_run.py",
            "--robot.type=dough_sim",
            "--robot.fidelity=fast",
            f"--robot.calibration_dir={tmp / 'calibration'}",
            "--teleop.type=scripted_test",
            f"--dataset.repo_id={STOCK_REPO}",
            f"--dataset.root={root}",
            f"--dataset.single_task={FREE_TEXT_TASK}",
            "--dataset.num_episodes=2",
            "--dataset.episode_time_s=1.2",
            "--dataset.reset_time_s=0",
            "--dataset.fps=5",
            "--dataset.push_to_hub=false",
            "--dataset.no_stamp=true",
            "--play_sounds=false",
        ],
        tmp,
        PYTHONPATH=str(ROBOTS),
    )
    features = json.loads((root / "meta" / "info.json").read_text())["features"]
    assert features[STOCK_IMAGE]["dtype"] == "video" and REWARD not in features and OBS_GOAL not in features
    return root


@pytest.fixture(scope="module")
def labelled(
    stock: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, subprocess.CompletedProcess]:
    """The stock dataset labelled with the command the README shows."""
    tmp = tmp_path_factory.mktemp("labelled")
    before = _digest(stock)
    new_root = tmp / "dough_stock_labelled"
    proc = _run(
        [
            BIN / "lerobot-dough",
            "label",
            f"--repo_id={STOCK_REPO}",
            f"--root={stock}",
            f"--new_root={new_root}",
            "--goal=block",
        ],
        tmp,
    )
    assert _digest(stock) == before  # never in place: the source is only read
    return new_root, proc


def test_stock_recording_labelled_trains_and_evaluates(
    stock: Path, labelled: tuple[Path, subprocess.CompletedProcess], tmp_path: Path
) -> None:
    new_root, proc = labelled
    source = LeRobotDataset(STOCK_REPO, root=stock, video_backend="pyav")
    ds = load_dough_dataset(LABELLED_REPO, root=new_root)  # the schema check of every dough consumer
    assert ds.num_episodes == source.num_episodes == 2
    assert ds.features[OBS_IMAGE]["shape"] == (POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE, 3)
    assert ds.features[OBS_STATE]["names"] == list(STATE_NAMES)  # the dough schema's, whatever the source's
    assert ds.meta.robot_type == "dough_sim" and ds.fps == source.fps
    goal = make_goal("block")
    for episode in range(2):
        src = source.meta.episodes[episode]
        out = ds.meta.episodes[episode]
        frames = range(int(src["dataset_from_index"]), int(src["dataset_to_index"]))
        assert int(out["length"]) == len(frames)  # n frames: n - 1 transitions and the terminal frame
        start = int(out["dataset_from_index"])
        ious = []
        for i, index in enumerate(frames):
            s, d = source[index], ds[start + i]
            camera = np.round(s[STOCK_IMAGE].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            shown = np.round(d[OBS_IMAGE].numpy().transpose(1, 2, 0) * 255).astype(np.uint8)
            np.testing.assert_array_equal(shown, policy_image(camera))  # the policy image of the frame
            ious.append(compute_reward(camera, goal).iou)
            np.testing.assert_allclose(d[OBS_GOAL].numpy(), goal)
            np.testing.assert_allclose(d[OBS_STATE].numpy(), s[OBS_STATE].numpy(), atol=1e-6)
            last = i == len(frames) - 1
            assert bool(d[DONE].item()) == last
            assert d["task"] == "block" and d[SOURCE].item() == SOURCE_CODES["human"]
            # The stored action of a transition is the recorded one; the terminal frame holds its state.
            np.testing.assert_allclose(
                d[ACTION].numpy(), (s[OBS_STATE] if last else s[ACTION]).numpy(), atol=1e-6
            )
        rewards = [ds[start + i][REWARD].item() for i in range(len(frames))]
        before = [ds[start + i][OBS_IOU].item() for i in range(len(frames))]
        np.testing.assert_allclose(rewards, [*ious[1:], ious[-1]], atol=1e-6)  # IoU(s_{t+1}); s_T at the end
        np.testing.assert_allclose(before, ious, atol=1e-6)
    assert (
        f"{new_root}: 2 episodes, {len(source) - 2} transitions ({LABELLED_REPO}); goals: block x2"
        in proc.stdout
    )

    run = tmp_path / "run"
    _run(
        [
            BIN / "lerobot-dough",
            "train",
            f"--dataset.repo_id={LABELLED_REPO}",
            f"--dataset.root={new_root}",
            f"--output_dir={run}",
            "--steps=2",
            "--batch_size=4",
            "--policy.encoder_channels=[8,8,8,8]",
            "--policy.hidden_dims=[32,32]",
            "--policy.device=cpu",
        ],
        tmp_path,
    )
    model = run / "checkpoints" / "last" / "pretrained_model"
    config = json.loads((model / "config.json").read_text())
    assert config["input_features"][OBS_IMAGE]["shape"] == [3, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE]
    assert config["input_features"][OBS_GOAL]["shape"] == [GOAL_WIDTH]

    evaluation = tmp_path / "eval"
    _run(
        [
            BIN / "lerobot-eval",
            f"--policy.path={model}",
            "--env.type=dough",
            "--env.task=goal_block",
            "--env.fidelity=fast",
            "--env.episode_length=2",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={evaluation}",
        ],
        tmp_path,
    )
    metrics = json.loads((evaluation / "dough_metrics.json").read_text())
    assert len(metrics["per_episode"]) == 1 and len(metrics["per_episode"][0]["ious"]) == 3


def test_an_existing_output_is_refused(
    stock: Path,
    labelled: tuple[Path, subprocess.CompletedProcess],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    new_root, _ = labelled
    (tmp_path / "empty").mkdir()  # an empty folder is somebody's too
    for existing in (new_root, tmp_path / "empty"):
        before = _digest(existing)
        with pytest.raises(SystemExit) as exit_:
            cli(
                [
                    "label",
                    f"--repo_id={STOCK_REPO}",
                    f"--root={stock}",
                    f"--new_root={existing}",
                    "--goal=dent",
                ]
            )
        errors = _error_lines(capsys.readouterr().err)
        assert exit_.value.code == 2 and len(errors) == 1, errors
        assert errors[0].startswith(f"lerobot-dough label: error: --new_root={existing} already exists"), (
            errors
        )
        assert _digest(existing) == before and existing.is_dir()


def test_a_missing_or_unknown_goal_is_one_error_line(
    stock: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    base = ["label", f"--repo_id={STOCK_REPO}", f"--root={stock}", f"--new_root={tmp_path / 'out'}"]
    cases = {
        # lerobot-record's task string names no goal, and none was given.
        (): [
            "no goal for episodes 0 ('Shape the dough'), 1 ('Shape the dough')",
            "--goal=",
            "--episode_goals=",
        ],
        ("--goal=heart",): ["--goal='heart' names no goal", "block", "place_r", "block@0.2"],
        ("--goal=block@0.9",): ["--goal='block@0.9'", "outside the workspace"],
        ('--episode_goals={"7": "dent"}',): ["--episode_goals names episodes [7]", "it has 2"],
        ('--episode_goals={"0": "dent"}',): ["no goal for episodes 1 ('Shape the dough')"],
    }
    for extra, words in cases.items():
        with pytest.raises(SystemExit) as exit_:
            cli([*base, *extra])
        err = capsys.readouterr().err
        errors = _error_lines(err)
        assert exit_.value.code == 2 and len(errors) == 1, (extra, err[-2000:])
        assert errors[0].startswith("lerobot-dough label: error:"), errors
        for word in words:
            assert word in errors[0], (extra, errors[0])
    assert not (tmp_path / "out").exists()


def _stock_like(
    root: Path, names: list[str], tasks: list[str], frames: int = 3, bad: tuple[int, int] | None = None
) -> list[list[np.ndarray]]:
    """A dataset as lerobot-rollout writes one after the robot keys gained LeRobot's ``.pos`` suffix (small camera
    images stored as images): state, action, camera. Returns the camera frames per episode."""
    features = {
        OBS_STATE: {"dtype": "float32", "shape": (4,), "names": names},
        ACTION: {"dtype": "float32", "shape": (4,), "names": names},
        STOCK_IMAGE: {"dtype": "image", "shape": (48, 64, 3), "names": ["height", "width", "channels"]},
    }
    ds = LeRobotDataset.create("local/rollout_like", fps=5, features=features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    images = []
    for e, task in enumerate(tasks):
        episode = []
        for t in range(frames):
            img = np.zeros((48, 64, 3), dtype=np.uint8)
            img[..., 2] = 160  # the blue curtain
            x0 = 20 + 12 * e + int(rng.integers(0, 4))  # overlapping the centred goal, then one right of it
            img[22 + t : 36, x0 : x0 + 20] = (40, 200, 60)  # green dough standing on the table row
            state = np.array([0.3 + 0.1 * t, 0.5, 0.0, 1.0], dtype=np.float32)
            action = np.array([0.4 + 0.1 * t, 0.6, 1.0, 0.5], dtype=np.float32)
            if (e, t) == bad:
                action[0] = 1.5  # outside the normalised image
            ds.add_frame({OBS_STATE: state, ACTION: action, STOCK_IMAGE: img, "task": task})
            episode.append(img)
        ds.save_episode()
        images.append(episode)
    ds.finalize()
    return images


def test_pos_names_task_strings_and_per_episode_goals(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``x.pos`` vector names are read by name; goals come from --episode_goals, else the episode's task."""
    names = [f"{k}.pos" for k in ACTION_NAMES]  # LeRobot's robot key convention
    images = _stock_like(tmp_path / "src", names, ["dent", FREE_TEXT_TASK])
    cli(
        [
            "label",
            "--repo_id=local/rollout_like",
            f"--root={tmp_path / 'src'}",
            f"--new_root={tmp_path / 'out'}",
            '--episode_goals={"1": "place_r"}',
            "--source=policy",
        ]
    )
    ds = load_dough_dataset("local/rollout_like_labelled", root=tmp_path / "out")
    place_r = EVAL_TASKS["place_r"]
    goals = [make_goal("dent"), make_goal(place_r.goal_name, x_offset=place_r.goal_offset)]
    for episode, (goal, task) in enumerate(zip(goals, ["dent", place_r.goal_name], strict=True)):
        start = int(ds.meta.episodes[episode]["dataset_from_index"])
        ious = [compute_reward(img, goal).iou for img in images[episode]]
        assert max(ious) > 0  # the frames overlap the goals: the check below compares real numbers
        for t in range(3):
            frame = ds[start + t]
            assert frame["task"] == task and frame[SOURCE].item() == SOURCE_CODES["policy"]
            np.testing.assert_allclose(frame[OBS_GOAL].numpy(), goal)
            np.testing.assert_allclose(frame[REWARD].item(), ious[min(t + 1, 2)], atol=1e-6)
            np.testing.assert_allclose(frame[OBS_STATE].numpy(), [0.3 + 0.1 * t, 0.5, 0.0, 1.0], atol=1e-6)
    # A value outside the cell's range is named with its episode and frame; no half-labelled copy stays.
    _stock_like(tmp_path / "bad", names, ["dent", "dent"], bad=(1, 2))
    with pytest.raises(SystemExit) as exit_:
        cli(
            [
                "label",
                "--repo_id=local/rollout_like",
                f"--root={tmp_path / 'bad'}",
                f"--new_root={tmp_path / 'y'}",
            ]
        )
    errors = _error_lines(capsys.readouterr().err)
    assert exit_.value.code == 2 and len(errors) == 1 and "episode 1, frame 2: action:" in errors[0], errors
    assert not (tmp_path / "y").exists()
    # Vector names that are not the cell's are refused by name.
    _stock_like(tmp_path / "other", ["a", "b", "c", "d"], ["dent"], frames=1)
    with pytest.raises(SystemExit) as exit_:
        cli(
            [
                "label",
                "--repo_id=local/rollout_like",
                f"--root={tmp_path / 'other'}",
                f"--new_root={tmp_path / 'x'}",
            ]
        )
    assert exit_.value.code == 2 and not (tmp_path / "x").exists()


def test_both_trainers_name_the_label_command_for_a_stock_dataset(stock: Path, tmp_path: Path) -> None:
    """A display-size camera column stops both trainers with one line that names the fix."""
    common = [f"--dataset.repo_id={STOCK_REPO}", f"--dataset.root={stock}", "--policy.device=cpu"]
    commands = {
        "lerobot-dough train": [BIN / "lerobot-dough", "train", *common, f"--output_dir={tmp_path / 'a'}"],
        "lerobot-train": [
            BIN / "lerobot-train",
            "--policy.type=iql",
            "--policy.push_to_hub=false",
            "--wandb.enable=false",
            "--num_workers=0",
            *common,
            f"--output_dir={tmp_path / 'b'}",
        ],
    }
    procs = {
        name: subprocess.Popen(
            [str(a) for a in args],
            cwd=tmp_path,
            env=_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, args in commands.items()
    }
    outputs = {name: p.communicate(timeout=400) for name, p in procs.items()}
    fix = "lerobot-dough label --repo_id=<dataset> --root=<its folder> --new_root=<new folder> --goal=<goal>"
    for name, (_, err) in outputs.items():
        lines = [line for line in err.splitlines() if "square (C, H, W)" in line]
        assert procs[name].returncode != 0 and lines, (name, err[-3000:])
        assert "(3, 480, 640) for observation.images.front" in lines[-1] and fix in lines[-1], lines[-1]
    _, err = outputs["lerobot-dough train"]
    assert procs["lerobot-dough train"].returncode == 2 and "Traceback" not in err, err[-3000:]
    assert len(_error_lines(err)) == 1


def test_a_pretrained_encoder_of_another_width_names_it_and_the_flag(
    labelled: tuple[Path, subprocess.CompletedProcess], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from safetensors.torch import save_file

    from lerobot_dough.policies.iql.encoder import GoalConditionedEncoder

    new_root, _ = labelled
    shape = (3, POLICY_IMAGE_SIZE, POLICY_IMAGE_SIZE)
    cases = {  # what lerobot-dough pretrain wrote -> what the error must say
        "width": (
            dict(feature_dim=8),
            ["encoder_feature_dim=8 (this policy: 16)", "--policy.encoder_feature_dim=8"],
        ),
        "channels": (dict(channels=(4, 4, 8, 8)), ["--policy.encoder_channels=[4,4,8,8]"]),
        "downsample": (dict(downsample=2), ["--policy.encoder_downsample=2"]),
    }
    for name, (sizes, words) in cases.items():
        kwargs = {"feature_dim": 16, "channels": (8, 8, 8, 8), "goal_hidden_dim": 16, **sizes}
        weights = tmp_path / f"{name}.safetensors"
        encoder = GoalConditionedEncoder(shape, goal_dim=GOAL_WIDTH, **kwargs)
        save_file({k: v.contiguous() for k, v in encoder.state_dict().items()}, str(weights))
        with pytest.raises(SystemExit) as exit_:
            cli(
                [
                    "train",
                    f"--dataset.repo_id={LABELLED_REPO}",
                    f"--dataset.root={new_root}",
                    f"--output_dir={tmp_path / name}",
                    "--steps=1",
                    "--policy.encoder_channels=[8,8,8,8]",
                    "--policy.goal_hidden_dim=16",
                    "--policy.hidden_dims=[16,16]",
                    "--policy.device=cpu",
                    f"--policy.pretrained_encoder_path={weights}",
                ]
            )
        err = capsys.readouterr().err
        assert exit_.value.code == 2 and "size mismatch" not in err, (name, err[-3000:])
        errors = _error_lines(err)
        assert len(errors) == 1 and errors[0].startswith("lerobot-dough train: error:"), (name, err[-3000:])
        for word in words:
            assert word in errors[0], (name, errors[0])
    # Weights of the policy's own sizes load (the check does not refuse a match).
    encoder = GoalConditionedEncoder(
        shape, GOAL_WIDTH, feature_dim=16, channels=(8, 8, 8, 8), goal_hidden_dim=16
    )
    from lerobot_dough.policies.iql.encoder import size_mismatch

    assert size_mismatch(encoder, {k: torch.zeros_like(v) for k, v in encoder.state_dict().items()}) is None


def test_goals_name_tasks_held_out_variants_and_offsets() -> None:
    from lerobot_dough.dataset.labelling import resolve_goal
    from lerobot_dough.envs.task_variants import get_task
    from lerobot_dough.utils.errors import DoughUserError

    variant = get_task("place_r@test_goal")
    assert variant.goal_offset != get_task("place_r").goal_offset
    for spec, (shape, offset) in {
        "place_r@test_goal": (variant.goal_name, variant.goal_offset),
        "place_r": (get_task("place_r").goal_name, get_task("place_r").goal_offset),
        "block@0.2": ("block", 0.2),
        "goal_snail": ("snail", 0.0),
    }.items():
        goal = resolve_goal(spec)
        assert (goal.name, goal.x_offset) == (shape, pytest.approx(offset)), spec
        np.testing.assert_allclose(goal.relief, make_goal(shape, GOAL_WIDTH, offset))
    with pytest.raises(DoughUserError, match="place_r@test_nowhere"):
        resolve_goal("place_r@test_nowhere")
