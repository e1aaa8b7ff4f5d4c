"""`lerobot-dough train-world-model` and `lerobot-dough evaluate-model` end to end on a tiny dataset."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from lerobot_dough.augment.checkpoints import WORLD_MODEL_FILE, load_world_model
from lerobot_dough.augment.episodes import read_episode
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.reward import dough_mask, iou
from lerobot_dough.reward.iou import resize_for_reward
from lerobot_dough.scripts.cli import main as cli_main

#: What train-world-model writes for the two models (weights and config of each).
MODEL_FILES = ("world_model.safetensors", "world_model.json", "diffusion.safetensors", "diffusion.json")


def test_train_then_evaluate(toy_root, tmp_path, capfd) -> None:
    out = tmp_path / "wm"
    common = ["--repo_id=local/toy", f"--root={toy_root}", "--image_size=32", "--channel_mults=[1,2]"]
    cli_main(
        [
            "train-world-model",
            *common,
            f"--output_dir={out}",
            "--dynamics_channels=8",
            "--diffusion_channels=8",
            "--steps_dynamics=8",
            "--steps_diffusion=8",
            "--batch_size=4",
            "--diffusion_batch_size=4",
            "--eval_every=4",
            "--dynamics_crop_min=0.8",
            "--dynamics_flip=true",
            "--k=3",
        ]
    )
    # without a terminal the progress bar is off, so every evaluation is logged instead
    log = capfd.readouterr().err
    assert "dynamics step 4/8: train loss" in log and "diffusion step 8/8: train loss" in log
    for name in (*MODEL_FILES, "split.json", "prediction.png"):
        assert (out / name).is_file(), name
    for model in ("dynamics", "diffusion"):
        rows = list(csv.DictReader((out / f"losses_{model}.csv").read_text().splitlines()))
        assert [int(r["step"]) for r in rows] == [4, 8]
        assert all(float(r["test_loss"]) > 0 for r in rows)
        assert (out / f"losses_{model}.png").stat().st_size > 1000
    # fine-tuning starts from the checkpoint's weights and architecture (lr 0: they must come back unchanged)
    tuned = tmp_path / "tuned"
    args = [*common, f"--output_dir={tuned}", "--which=dynamics", "--steps_dynamics=2", "--eval_every=2"]
    args += ["--batch_size=4", "--dynamics_channels=4", "--lr=0", f"--init_dynamics={out / WORLD_MODEL_FILE}"]
    cli_main(["train-world-model", *args])
    before, after = load_world_model(out), load_world_model(tuned)
    assert after.config == before.config and after.config.base_channels == 8
    assert all(torch.equal(v, after.state_dict()[k]) for k, v in before.state_dict().items())
    # --widen grows the checkpoint: twice the channels, the same predictions
    wide = tmp_path / "wide"
    kept = [arg for arg in args if not arg.startswith("--output_dir")]
    cli_main(["train-world-model", *kept, f"--output_dir={wide}", "--widen=2"])
    grown, narrow = load_world_model(wide), before
    assert grown.config.base_channels == 16
    x, a = torch.rand(2, 3, 32, 32) * 2 - 1, torch.rand(2, 4)
    with torch.no_grad():
        torch.testing.assert_close(grown(x, a, a), narrow(x, a, a), atol=1e-5, rtol=1e-4)
    capfd.readouterr()
    for bad, message in (
        ([*args[:-1], "--widen=2"], "--widen=2 needs"),
        ([*args, "--image_size=16"], "works at 32 px but --image_size is 16"),
    ):
        with pytest.raises(SystemExit) as refused:  # a user's mistake: one line and exit code 2
            cli_main(["train-world-model", *bad])
        assert refused.value.code == 2 and message in capfd.readouterr().err
    for missing in ("missing.pt", "missing.safetensors"):
        with pytest.raises(FileNotFoundError, match="--init_dynamics: no checkpoint at"):
            cli_main(["train-world-model", *args[:-1], f"--init_dynamics={tmp_path / missing}"])
    cli_main(
        [
            "evaluate-model",
            "--repo_id=local/toy",
            f"--root={toy_root}",
            f"--models_dir={out}",
            "--k=3",
            "--static_repeats=2",
        ]
    )
    table = (out / "table_6_1.md").read_text()
    assert table.count("| U_theta") == 8  # U_theta, one step, + U_psi, dough kept: (all states, last state)
    assert table.count("| no change (s_0 copied) |") == 2  # the required no-change baseline row
    rows = list(csv.DictReader((out / "table_6_1.csv").read_text().splitlines()))
    assert [r["model"] for r in rows[::2]] == [
        "copy",
        "previous",
        "resize",
        "none",
        "one_step",
        "all",
        "outside_dough",
    ]
    for r in rows:
        assert 0.0 <= float(r["min"]) <= float(r["mean"]) <= float(r["max"]) <= 1.0
    # the copy row is exactly (masks at the policy image size, as the reward pipeline computes them) the IoU of s_0's dough mask with every later true state's
    ds = load_dough_dataset("local/toy", root=toy_root)
    test = json.loads((out / "split.json").read_text())["test"]
    masks = [[dough_mask(resize_for_reward(im)) for im in read_episode(ds, e).images] for e in test]
    copy_all = np.mean([iou(m[0], x) for m in masks for x in m[1:]])
    copy_row = next(r for r in rows if r["model"] == "copy" and r["iou"] == "all")
    assert float(copy_row["mean"]) == pytest.approx(copy_all, abs=1e-6)
    # U_psi alone on unchanged s_0: keeping the dough pixels keeps the dough's mask, whole-image re-projection
    # with a barely trained U_psi does not
    static = {
        r["model"]: r
        for r in csv.DictReader((out / "static_reprojection.csv").read_text().splitlines())
        if r["iou"] == "all"
    }
    assert float(static["outside_dough"]["mean"]) >= 0.9
    assert float(static["outside_dough"]["mean"]) > float(static["all"]["mean"])
