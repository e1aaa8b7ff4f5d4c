"""The command lines of README.md and docs/, run as a user runs them: the real console script, in a subprocess.

Flags are the documented ones; only sizes (episodes, steps, attempts) are made small and output paths point
into the test's folder, so that each command gets past parsing and does its work in seconds.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from process_output import OutputLines

BIN = Path(sys.executable).parent
DOUGH = str(BIN / "lerobot-dough")
#: Small sizes appended to the documented collect command (the quick preset takes minutes on 2 cores); two
#: workers, so that the workers' console is checked too.
SMALL_COLLECT = ["--num_sessions=2", "--goals=[block]", "--max_steps=2", "--workers=2"]


def _env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", OMP_NUM_THREADS="1", MPLBACKEND="Agg")
    env["HF_LEROBOT_HOME"] = str(tmp_path / "lerobot_home")
    env["HF_LEROBOT_CALIBRATION"] = str(tmp_path / "lerobot_home" / "calibration")
    return env


def run_dough(args: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``lerobot-dough ARGS`` in ``cwd``; the output is attached to any assertion about it.

    The output is decoded here rather than in text mode, which would turn a progress bar's carriage returns
    into line breaks: lines are counted as a terminal or a log file shows them.
    """
    proc = subprocess.run(
        [DOUGH, *args], cwd=cwd, env=_env(cwd), capture_output=True, timeout=timeout, check=False
    )
    return subprocess.CompletedProcess(
        proc.args, proc.returncode, proc.stdout.decode(errors="replace"), proc.stderr.decode(errors="replace")
    )


def _ok(proc: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert proc.returncode == 0, (proc.stdout[-3000:], proc.stderr[-5000:])
    return proc


@pytest.fixture(scope="module")
def collect_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    """The README's collect command (small sizes): the dataset the other commands read, and its output."""
    cwd = tmp_path_factory.mktemp("readme")
    proc = _ok(
        run_dough(
            [
                "collect",
                "--repo_id=local/dough_src",
                "--root=outputs/data/dough_src",
                "--preset=quick",
                *SMALL_COLLECT,
            ],
            cwd,
        )
    )
    return cwd / "outputs" / "data" / "dough_src", proc


@pytest.fixture(scope="module")
def collected(collect_run: tuple[Path, subprocess.CompletedProcess[str]]) -> Path:
    return collect_run[0]


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_readme_collect_writes_a_dough_dataset_and_a_readable_console(
    collect_run: tuple[Path, subprocess.CompletedProcess[str]],
) -> None:
    from lerobot_dough.dataset.loading import load_dough_dataset

    root, proc = collect_run
    ds = load_dough_dataset("local/dough_src", root=root)
    assert ds.num_episodes == 2
    assert json.loads((root / "meta" / "dough_collect_summary.json").read_text())["episodes"] == 2
    # No library tracebacks or per-shard bars (from the command or its two workers), the video decoder chosen
    # at most once, one bar and the summary.
    out = proc.stdout + proc.stderr
    assert "Traceback" not in out
    assert "Map:" not in out and "Generating train split" not in out and "Copy data and videos" not in out
    assert out.count("video decoding:") <= 1 and "libtorchcodec" not in out
    assert "collection summary" in out and out.count("\n") < 40, out  # lines, as wc -l counts them


def _play_one_click(url: str) -> None:
    """Start a game over the page's WebSocket, click once, wait for the result, stop (commits the episode)."""
    from websockets.sync.client import connect

    with connect(url.replace("http://", "ws://") + "ws", open_timeout=30) as ws:

        def until(pred) -> dict:
            for _ in range(2000):
                message = ws.recv(timeout=60)
                if isinstance(message, str) and pred(msg := json.loads(message)):
                    return msg
            raise AssertionError("no matching message")

        ws.send(json.dumps({"type": "start", "name": "Ann", "mode": "game"}))
        until(lambda m: m["type"] == "state" and m.get("session") is not None and not m["busy"])
        ws.send(json.dumps({"type": "click", "x": 0.3, "y": 0.5, "gamma": 1, "d": 0.8}))
        until(lambda m: m["type"] == "state" and (m.get("session") or {}).get("turn") == 1 and not m["busy"])
        ws.send(json.dumps({"type": "stop"}))
        until(lambda m: m["type"] == "state" and m.get("session") is None)


@pytest.mark.slow
def test_readme_play_command_with_the_simulated_robot_records_a_click(tmp_path: Path) -> None:
    # The README's game command; --port=0 (a free port) and --db_path keep the test off shared resources.
    args = [
        "play",
        "--robot.type=dough_sim",
        "--repo_id=local/dough_game",
        "--root=outputs/dough_game/dataset",
    ]
    proc = subprocess.Popen(
        [DOUGH, *args, "--port=0", "--db_path=game.sqlite", "--robot.fidelity=fast"],
        cwd=tmp_path,
        env=_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        line = OutputLines(proc).until("The dough game is running: open ", timeout=240)
        url = line.split("open ", 1)[1].split()[0]
        _play_one_click(url)
        proc.send_signal(signal.SIGINT)  # Ctrl+C, as the start-up line says
        assert proc.wait(timeout=120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    from lerobot_dough.dataset.loading import load_dough_dataset

    root = tmp_path / "outputs" / "dough_game" / "dataset"
    ds = load_dough_dataset("local/dough_game", root=root)
    assert ds.num_episodes == 1 and ds.meta.total_frames >= 2
    # The game wrote the dataset card when it stopped.
    assert "- episodes: 1, transitions:" in (root / "README.md").read_text()


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_documented_evaluate_on_a_robot_runs_the_attempts(collected: Path, tmp_path: Path) -> None:
    # docs/experiment.md's robot evaluation, on the simulated robot, pi_random only, one short task.
    proc = _ok(
        run_dough(
            [
                "evaluate",
                "--robot.type=dough_sim",
                "--robot.fidelity=fast",
                "--policies=[random=random]",
                "--random_repo_id=local/dough_src",
                f"--random_root={collected}",
                "--tasks=[dent]",
                "--n_attempts=2",
                "--confirm_start=false",
                "--save_gifs=false",
                "--output_dir=eval",
            ],
            tmp_path,
        )
    )
    out = tmp_path / "eval"
    assert (out / "table_6_3_last_state.md").is_file(), proc.stderr[-3000:]
    assert (out / "references" / "dent.png").is_file() and (out / "start_state_errors.csv").is_file()
    assert len(json.loads((out / "results.json").read_text())) == 2


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_readme_augment_crop_command(collected: Path, tmp_path: Path) -> None:
    from lerobot_dough.dataset.loading import load_dough_dataset

    _ok(
        run_dough(
            [
                "augment",
                "--method=crop",
                "--factor=3",
                "--source_repo_id=local/dough_src",
                f"--source_root={collected}",
                "--output_repo_id=local/dough_crop3",
                "--output_root=outputs/data/dough_crop3",
            ],
            tmp_path,
        )
    )
    ds = load_dough_dataset("local/dough_crop3", root=tmp_path / "outputs" / "data" / "dough_crop3")
    assert ds.num_episodes >= 2


@pytest.mark.slow
def test_documented_record_commands_on_the_simulated_robot(tmp_path: Path) -> None:
    # docs/hardware.md: lerobot-dough record --robot.type=dough_sim --source=scripted ... --num_episodes=5
    _ok(
        run_dough(
            [
                "record",
                "--robot.type=dough_sim",
                "--robot.fidelity=fast",
                "--source=scripted",
                "--repo_id=me/dough",
                "--num_episodes=1",
                "--root=rec",
                "--max_steps=2",
            ],
            tmp_path,
        )
    )
    from lerobot_dough.dataset.loading import load_dough_dataset

    assert load_dough_dataset("me/dough", root=tmp_path / "rec").num_episodes == 1


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        ["record", "--help"],
        ["play", "--robot.type=ur5_robotiq", "--robot.robot_ip=192.0.2.10", "--help"],
        ["evaluate", "--robot.type=ur5_robotiq", "--robot.robot_ip=192.0.2.10", "--help"],
        ["record", "--robot.type=dough_sim", "--source=teleop", "--teleop.type=dough_game", "--help"],
    ],
    ids=lambda a: " ".join(a),
)
def test_documented_robot_flags_parse(args: list[str], tmp_path: Path) -> None:
    # Real hardware is not here: these must at least get through draccus with the documented robot types.
    proc = _ok(run_dough(args, tmp_path))
    assert "invalid choice" not in proc.stderr


def _readme_python_block() -> str:
    text = (Path(__file__).parents[1] / "README.md").read_text()
    start = text.index("```python\n") + len("```python\n")
    return text[start : text.index("```", start)]


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_readme_fast_train_then_plain_python_loading(collected: Path, tmp_path: Path) -> None:
    """The README's fast-trainer command (few steps), then its Python lines, typed into a fresh interpreter."""
    _ok(
        run_dough(
            [
                "train",
                "--dataset.repo_id=local/dough_src",
                f"--dataset.root={collected}",
                "--output_dir=outputs/train/iql_fast",
                "--steps=2",
                "--batch_size=4",
                "--eval_freq=0",
            ],
            tmp_path,
        )
    )
    script = _readme_python_block() + "\nprint(type(policy).__name__, len(preprocessor.steps) > 0)\n"
    proc = subprocess.run(
        [sys.executable, "-c", script],
        cwd=tmp_path,
        env=_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-2:] == ["IQLPolicy", "True"]


def _documented_lerobot_eval() -> list[str]:
    """docs/tasks.md's lerobot-eval command (its "What lerobot-eval reports" block), split as a shell splits it."""
    text = (Path(__file__).parents[1] / "docs" / "tasks.md").read_text()
    section = text[text.index("### What lerobot-eval reports") :]
    start = section.index("```bash\n") + len("```bash\n")
    command = shlex.split(section[start : section.index("```", start)].replace("\\\n", " "))
    assert command[0] == "lerobot-eval", command
    return command


def test_readme_shows_the_documented_lerobot_eval_command() -> None:
    readme = " ".join((Path(__file__).parents[1] / "README.md").read_text().replace("\\\n", " ").split())
    assert " ".join(_documented_lerobot_eval()) in readme


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_documented_lerobot_eval_writes_the_dough_metrics_and_videos(collected: Path, tmp_path: Path) -> None:
    # A checkpoint at the documented path, from the fast trainer (same checkpoint format as lerobot-train's).
    _ok(
        run_dough(
            [
                "train",
                "--dataset.repo_id=local/dough_src",
                f"--dataset.root={collected}",
                "--output_dir=outputs/train/iql",
                "--steps=2",
                "--batch_size=4",
                "--eval_freq=0",
            ],
            tmp_path,
        )
    )
    # The documented command, made small: the last of a repeated flag wins.
    small = ["--env.fidelity=fast", "--env.episode_length=2", "--eval.n_episodes=1"]
    proc = _ok(
        subprocess.run(
            [str(BIN / "lerobot-eval"), *_documented_lerobot_eval()[1:], *small],
            cwd=tmp_path,
            env=_env(tmp_path),
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
    )
    out = tmp_path / "outputs" / "eval" / "dent"
    metrics = json.loads((out / "dough_metrics.json").read_text())
    assert metrics["aggregated"]["n_episodes"] == 1 and metrics["env"]["task"] == "dent"
    (episode,) = metrics["per_episode"]
    assert episode["final_iou"] == episode["ious"][-1] and len(episode["ious"]) == 3
    assert (out / "eval_info.json").is_file() and (
        out / "videos" / "dough_0" / "eval_episode_0.mp4"
    ).is_file()
    assert "dough metrics over 1 episodes" in proc.stderr


# --- The README's ready configs (configs/), run through the stock scripts -------------------------------------

README = Path(__file__).parents[1] / "README.md"
#: The config files of the README's "Ready configs" commands that the tests below run.
RUN_CONFIGS = (
    "configs/train/iql.yaml",
    "configs/train/act.yaml",
    "configs/eval/dough.yaml",
    "configs/experiment/quick.yaml",
)
#: Small sizes appended to the documented lerobot-train commands (the last of a repeated flag wins).
SMALL_TRAIN = [
    "--steps=2",
    "--batch_size=4",
    "--save_freq=2",
    "--log_freq=1",
    "--num_workers=0",
    "--policy.device=cpu",
]
#: The tiny experiment of tests/experiment/test_pipeline.py, as flags over the documented quick config, plus
#: two ACT steps (through configs/train/act.yaml).
TINY_EXPERIMENT = {
    "collect.num_episodes": 2,
    "collect.max_steps": 2,
    "collect.practice_episodes": 0,
    "pretrain.epochs": 1,
    "train.steps": 4,
    "train.batch_size": 8,
    "train.eval_freq": 0,
    "bc_steps": 2,
    "act_steps": 2,
    "evaluate.tasks": ["dent@test_left"],  # one practised task and one held-out variant
    "rounds.episodes": 1,
}


def _changed(config, changes: dict[str, object]):
    """``config`` with ``changes`` (dotted paths into its nested configs) made, as the flags make them."""
    from dataclasses import replace

    nested: dict[str, dict[str, object]] = {}
    top = {}
    for path, value in changes.items():
        head, _, rest = path.partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            top[head] = value
    top |= {head: _changed(getattr(config, head), inner) for head, inner in nested.items()}
    return replace(config, **top)


def _readme_config_commands() -> dict[str, list[str]]:
    """The README's "Ready configs" commands, split as a shell splits them, by their config file."""
    text = README.read_text()
    section = text[text.index("## Ready configs") :]
    start = section.index("```bash\n") + len("```bash\n")
    commands = {}
    for line in section[start : section.index("```", start)].splitlines():
        if words := shlex.split(line, comments=True):
            (config,) = [w.removeprefix("--config_path=") for w in words if w.startswith("--config_path=")]
            commands[config] = words
    return commands


def _config_file(name: str) -> dict:
    import yaml

    return yaml.safe_load((Path(__file__).parents[1] / name).read_text())


def _checkout_like(cwd: Path, dataset: Path | None = None) -> Path:
    """``cwd`` laid out as a checkout where the README's collect command ran: configs/ and the dataset."""
    from lerobot_dough.constants import CONFIGS_DIR

    (cwd / "configs").symlink_to(CONFIGS_DIR)
    if dataset is not None:
        (cwd / "outputs" / "data").mkdir(parents=True)
        (cwd / "outputs" / "data" / "dough_src").symlink_to(dataset)
    return cwd


def _run_documented(words: list[str], extra: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """A documented command (its console script from this environment) with ``extra`` flags appended."""
    if words[0] == "lerobot-dough":
        return _ok(run_dough([*words[1:], *extra], cwd, timeout=600))
    proc = subprocess.run(
        [str(BIN / words[0]), *words[1:], *extra],
        cwd=cwd,
        env=_env(cwd),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    return _ok(proc)


def test_every_readme_config_command_is_run_by_a_test() -> None:
    commands = _readme_config_commands()
    assert sorted(commands) == sorted(RUN_CONFIGS)
    assert all((Path(__file__).parents[1] / name).is_file() for name in commands)


def _policy_keys_kept(file: dict, model: Path) -> None:
    """The checkpoint's policy config holds every policy setting of the config file."""
    saved = json.loads((model / "config.json").read_text())
    assert {k: saved[k] for k in file["policy"]} == file["policy"]


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_readme_iql_config_trains_with_lerobot_train_and_the_eval_config_runs_it(
    collected: Path, tmp_path: Path
) -> None:
    cwd = _checkout_like(tmp_path, collected)
    commands = _readme_config_commands()
    train = _config_file("configs/train/iql.yaml")
    _run_documented(commands["configs/train/iql.yaml"], SMALL_TRAIN, cwd)
    model = cwd / train["output_dir"] / "checkpoints" / "last" / "pretrained_model"
    _policy_keys_kept(train, model)
    run = json.loads((model / "train_config.json").read_text())
    assert run["dataset"] == {**run["dataset"], **train["dataset"]} and run["batch_size"] == 4

    evaluation = _config_file("configs/eval/dough.yaml")
    assert (cwd / evaluation["policy"]["path"]).resolve() == model.resolve()  # the checkpoint just trained
    # No --policy.* flag: LeRobot takes them only beside --policy.path (the file's comment); the checkpoint's
    # device is the CPU already.
    small = ["--env.fidelity=fast", "--env.episode_length=2", "--eval.n_episodes=1"]
    proc = _run_documented(commands["configs/eval/dough.yaml"], small, cwd)
    out = cwd / evaluation["output_dir"]
    metrics = json.loads((out / "dough_metrics.json").read_text())  # found through the config file
    assert metrics["env"]["task"] == evaluation["env"]["task"] and metrics["aggregated"]["n_episodes"] == 1
    assert (out / "eval_info.json").is_file() and list((out / "videos").rglob("*.mp4"))
    assert "dough metrics over 1 episodes" in proc.stderr


@pytest.mark.slow
@pytest.mark.xdist_group("readme_dataset")
def test_readme_act_config_trains_with_lerobot_train(collected: Path, tmp_path: Path) -> None:
    cwd = _checkout_like(tmp_path, collected)
    act = _config_file("configs/train/act.yaml")
    _run_documented(_readme_config_commands()["configs/train/act.yaml"], SMALL_TRAIN, cwd)
    model = cwd / act["output_dir"] / "checkpoints" / "last" / "pretrained_model"
    _policy_keys_kept(act, model)
    assert (model / "model.safetensors").is_file()


@pytest.mark.slow
def test_readme_experiment_config_runs_and_resumes_as_its_preset(tmp_path: Path) -> None:
    """The documented --config_path run (tiny sizes as flags), then --preset=quick with the same flags resumes it:
    the file and the preset name are one set of settings."""
    from lerobot_dough.experiment import pipeline

    cwd = _checkout_like(tmp_path)
    flags = ["--workers=1", "--variants=[src]"]
    flags += [
        f"--settings.{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"
        for k, v in TINY_EXPERIMENT.items()
    ]
    _run_documented(_readme_config_commands()["configs/experiment/quick.yaml"], flags, cwd)
    out = cwd / "outputs" / "experiment"
    stages = {p.stem: p.stat().st_mtime_ns for p in (out / "stages").glob("*.json")}
    assert {"collect", "pretrain", "iql_src_s0", "bc_s0", "act", "evaluate"} <= set(stages)
    results = json.loads((out / "evaluate" / "practised" / "results.json").read_text())
    assert {"iql_src_s0", "bc_s0", "act", "scripted"} <= {r["policy"] for r in results}
    expected = pipeline.resume_settings("quick", 0, _changed(pipeline.PRESETS["quick"], TINY_EXPERIMENT))
    assert json.loads((out / "settings.json").read_text()) == json.loads(json.dumps(expected))

    proc = _ok(run_dough(["experiment", "--preset=quick", *flags], cwd, timeout=600))
    assert {p.stem: p.stat().st_mtime_ns for p in (out / "stages").glob("*.json")} == stages
    assert "stage collect: done earlier, skipped" in proc.stderr


def test_readme_command_that_finds_the_configs_of_an_installed_package(tmp_path: Path) -> None:
    from lerobot_dough.constants import CONFIGS_DIR

    section = README.read_text()[README.read_text().index("## Ready configs") :]
    command = shlex.split(section[section.index("`python -c") + 1 :].split("`", 1)[0])
    proc = subprocess.run(
        [sys.executable, *command[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert Path(proc.stdout.strip()) == CONFIGS_DIR and (CONFIGS_DIR / "train" / "iql.yaml").is_file()


def _documented_block(doc: str, heading: str) -> list[list[str]]:
    """The commands of the first ``bash`` block after ``heading`` in ``docs/<doc>``, split as a shell splits them."""
    text = (Path(__file__).parents[1] / "docs" / doc).read_text()
    section = text[text.index(heading) :]
    start = section.index("```bash\n") + len("```bash\n")
    block = section[start : section.index("```", start)].replace("\\\n", " ")
    return [shlex.split(line) for line in block.splitlines() if line.strip()]


def _small(command: list[str], **sizes: int) -> list[str]:
    """``command`` with the size flags in ``sizes`` set to small values (the other flags as documented)."""
    out = [a for a in command if a.split("=")[0].lstrip("-") not in sizes]
    assert len(command) - len(out) == len(sizes), (command, sizes)
    return out + [f"--{k}={v}" for k, v in sizes.items()]


def test_documented_import_arrays_then_train_with_eval_env_and_cache(tmp_path: Path) -> None:
    """docs/dataset.md's own-data block: Pendulum arrays -> import-arrays -> train with --eval_env and
    --cache_dir; a second training start reads the cached buffer."""
    import gymnasium as gym

    env, rng = gym.make("Pendulum-v1"), np.random.default_rng(0)
    rows: dict[str, list] = {k: [] for k in ("observations", "actions", "rewards", "timeouts")}
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        for t in range(200):
            action = rng.uniform(-2, 2, size=1).astype(np.float32)
            nxt, reward, *_ = env.step(action)
            for key, value in zip(rows, (obs, action, reward, t == 199), strict=True):
                rows[key].append(value)
            obs = nxt
    np.savez(tmp_path / "pendulum.npz", **{k: np.asarray(v) for k, v in rows.items()})

    imports, train = _documented_block("dataset.md", "## Your own data: from arrays")
    assert imports[:2] == ["lerobot-dough", "import-arrays"] and train[:2] == ["lerobot-dough", "train"]
    out = _ok(run_dough(imports[1:], tmp_path))
    assert "400 frames, 2 episodes" in out.stdout
    first = _ok(run_dough(_small(train[1:], steps=20, eval_freq=10), tmp_path))
    returns = (tmp_path / "outputs" / "pendulum_iql" / "eval_env.csv").read_text().splitlines()
    assert returns[0] == "step,return_mean,return_std" and [r.split(",")[0] for r in returns[1:]] == [
        "10",
        "20",
    ]
    assert all(-2000 < float(r.split(",")[1]) < 0 for r in returns[1:])  # Pendulum's returns: 200 steps <= 0
    assert "Cache written" in first.stderr and len(list((tmp_path / "outputs" / "buffers").iterdir())) == 1
    base = [a for a in train[1:] if not a.startswith(("--output_dir", "--eval_env"))]
    second = _ok(run_dough(_small([*base, "--output_dir=outputs/again"], steps=2, eval_freq=0), tmp_path))
    assert "Cache reused" in second.stderr, second.stderr[-2000:]
    # An env that does not fit the data, or an id gymnasium does not know, is named in one line.
    for env_id, message in [
        ("CartPole-v1", "CartPole-v1: its observations have shape (4,), the dataset's (3,)"),
        ("Pendulum-v2", "Did you mean Pendulum-v1"),
    ]:
        args = [*base, f"--output_dir=outputs/{env_id}", f"--eval_env={env_id}"]
        proc = run_dough(_small(args, steps=2, eval_freq=0), tmp_path)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr[-1500:]
        assert "Traceback" not in proc.stderr
