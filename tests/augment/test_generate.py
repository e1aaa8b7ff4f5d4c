"""Algorithm 1 and `lerobot-dough augment`: transitions, rewards, schema, resumption, shard + merge."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from lerobot.datasets import LeRobotDataset

from lerobot_dough.augment.checkpoints import load_diffusion, load_world_model
from lerobot_dough.augment.diffusion import ReprojectionModel
from lerobot_dough.augment.episodes import read_episode
from lerobot_dough.augment.generate import AugmentConfig, augment
from lerobot_dough.augment.model_aug import ModelAugConfig, ModelAugmenter, perturb_actions
from lerobot_dough.augment.world_model import WorldModel
from lerobot_dough.constants import AUGMENT_PARAMS, OBS_IOU, REWARD, SOURCE, SOURCE_CODES
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.reward import compute_reward
from lerobot_dough.scripts.cli import main as cli_main


def _models(d: Path) -> tuple[WorldModel, ReprojectionModel]:
    return load_world_model(d), load_diffusion(d)


def test_perturbation_moves_actions_and_states_together() -> None:
    actions = np.array([[0.5, 0.5, 0, 0.5], [0.6, 0.4, 1, 0.2], [0.6, 0.4, 1, 0.2]], np.float32)
    states = np.array([[0.5, 0.3, 0, 1.0], [0.5, 0.5, 0, 0.5], [0.6, 0.4, 1, 0.2]], np.float32)
    a, s = perturb_actions(actions, states, np.random.default_rng(0), 0.05, 0.1)
    assert not np.allclose(a[:2], actions[:2])
    np.testing.assert_allclose(a[:2, 2], actions[:2, 2])  # gamma untouched
    np.testing.assert_allclose(s[1:] - states[1:], a[:-1] - actions[:-1], atol=1e-6)
    np.testing.assert_allclose(a[-1], s[-1])  # terminal hold action


@pytest.mark.parametrize("mode", ["none", "all", "outside_dough"])
def test_algorithm_1_yields_transitions_with_pipeline_rewards(toy_root, tiny_models, mode) -> None:
    world, diffusion = _models(tiny_models)
    aug = ModelAugmenter(world, diffusion, ModelAugConfig(k=4, reproject=mode, batch_size=2))
    src = LeRobotDataset("local/toy", root=toy_root)
    eps = [read_episode(src, i) for i in range(3)]
    out = list(aug.augment(eps, np.random.default_rng(0), seed=3))
    assert len(out) == 3
    for ep, new in zip(eps, out, strict=True):
        assert new.length == ep.length and new.images.shape == ep.images.shape
        np.testing.assert_array_equal(new.images[0], ep.images[0])  # starts from s_0
        assert not np.array_equal(new.images[1:], ep.images[1:])
        for t in range(new.length - 1):  # reward of s_{t+1} from the reward pipeline
            assert new.frames[REWARD][t, 0] == pytest.approx(
                compute_reward(new.images[t + 1], new.goals[t]).iou
            )
            assert new.frames[OBS_IOU][t + 1, 0] == pytest.approx(new.frames[REWARD][t, 0])
        assert (new.frames[SOURCE] == SOURCE_CODES["model"]).all()
        assert new.frames[AUGMENT_PARAMS][0][4] == 4  # K recorded


def _cfg(toy_root: Path, out: Path, **kw) -> AugmentConfig:
    return AugmentConfig(
        source_repo_id="local/toy",
        source_root=str(toy_root),
        output_repo_id="local/out",
        output_root=str(out),
        **kw,
    )


def test_augment_all_writes_a_dough_dataset(toy_root, tiny_models, tmp_path) -> None:
    out = tmp_path / "all"
    cfg = _cfg(toy_root, out, method="all", factor=1, models_dir=str(tiny_models), k=3, part_size=4)
    augment(cfg)
    ds = load_dough_dataset("local/out", root=out)  # the package's own schema check
    src = LeRobotDataset("local/toy", root=toy_root)
    assert ds.meta.total_episodes == 3 + 2 * 3
    assert ds.meta.total_frames == 3 * src.meta.total_frames
    assert set(ds.meta.features) == set(src.meta.features)
    sources = np.asarray(ds.hf_dataset.with_format("numpy")[SOURCE]).ravel()
    assert (sources == SOURCE_CODES["crop"]).sum() == (sources == SOURCE_CODES["model"]).sum() == 15
    item = ds[len(ds) - 1]
    assert item["observation.image"].shape == (3, 32, 32)
    records = [json.loads(line) for line in (out / EPISODES_SIDECAR).read_text().splitlines()]
    assert [r["episode_index"] for r in records] == list(range(9))
    assert records[3]["meta"]["method"] == "crop" and records[-1]["meta"]["method"] == "model"
    assert not out.with_name(out.name + ".parts").exists()
    np.testing.assert_array_equal(read_episode(ds, 0).images, read_episode(src, 0).images)  # source kept
    card = (out / "README.md").read_text()  # the dataset card, written locally as a push would
    assert "- episodes: 9, transitions:" in card and "crop: 15, model: 15" in card  # frames by source


def test_augment_resumes_finished_parts(toy_root, tmp_path, monkeypatch) -> None:
    out = tmp_path / "crop"
    cfg = _cfg(toy_root, out, method="crop", factor=2, part_size=2)
    from lerobot_dough.augment import generate

    real = generate.generate_part
    calls: list[int] = []

    def crash_on_second(*args, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # a kill in the middle of the run
        return real(*args, **kw)

    monkeypatch.setattr(generate, "generate_part", crash_on_second)
    with pytest.raises(KeyboardInterrupt):
        augment(cfg)
    monkeypatch.setattr(generate, "generate_part", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    augment(cfg)
    assert len(calls) == 2 + 2  # 3 parts: 1 finished before the crash, 2 redone
    first = LeRobotDataset("local/out", root=out)
    fresh = tmp_path / "fresh"
    augment(_cfg(toy_root, fresh, method="crop", factor=2, part_size=6))
    again = LeRobotDataset("local/out", root=fresh)
    for e in range(first.meta.total_episodes):  # same result whatever the part layout / interruption
        np.testing.assert_array_equal(read_episode(first, e).images, read_episode(again, e).images)


def test_local_workers_write_the_same_dataset(toy_root, tmp_path) -> None:
    """--workers=2 spreads the parts over two processes; the output is the one-process output."""
    one, two = tmp_path / "one", tmp_path / "two"
    augment(_cfg(toy_root, one, method="crop", factor=2, part_size=2))
    augment(_cfg(toy_root, two, method="crop", factor=2, part_size=2, workers=2))
    a, b = LeRobotDataset("local/out", root=one), LeRobotDataset("local/out", root=two)
    assert a.meta.total_episodes == b.meta.total_episodes == 3 + 6
    for e in range(a.meta.total_episodes):
        ea, eb = read_episode(a, e), read_episode(b, e)
        assert ea.frames.keys() == eb.frames.keys()
        for key in ea.frames:
            np.testing.assert_array_equal(ea.frames[key], eb.frames[key], err_msg=key)
    assert not (two.parent / "two.parts").exists()


def test_cli_shard_and_merge_with_torchrun(toy_root, tmp_path) -> None:
    out = tmp_path / "sharded"
    torchrun = Path(sys.executable).with_name("torchrun")
    cmd = [
        str(torchrun),
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "lerobot_dough.scripts.augment",
        "--method=crop",
        "--factor=2",
        "--part_size=3",
        "--source_repo_id=local/toy",
        f"--source_root={toy_root}",
        "--output_repo_id=local/sharded",
        f"--output_root={out}",
        "--merge_timeout_s=120",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=170, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ds = load_dough_dataset("local/sharded", root=out)
    assert ds.meta.total_episodes == 3 + 6
    params = np.asarray(ds.hf_dataset.with_format("numpy")[AUGMENT_PARAMS])
    src_eps = sorted({(int(p[0]), int(p[1])) for p in params[15:]})
    assert src_eps == [(c, e) for c in (1, 2) for e in range(3)]  # every (copy, episode) exactly once


def test_cli_rejects_bad_arguments(toy_root, tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as refused:  # a user's mistake: one line and exit code 2
        cli_main(["augment", "--method=blur", "--source_repo_id=a", "--output_repo_id=b"])
    assert refused.value.code == 2 and "--method must be one of" in capsys.readouterr().err
    with pytest.raises(ValueError, match="models_dir"):
        augment(_cfg(toy_root, tmp_path / "x", method="model"))
    with pytest.raises(ValueError, match="out of range"):
        augment(_cfg(toy_root, tmp_path / "y", episodes=[7]))
