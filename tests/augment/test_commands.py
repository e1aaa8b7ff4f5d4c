"""`lerobot-dough train-world-model` and `lerobot-dough evaluate-model` end to end on a tiny dataset."""

from __future__ import annotations

import csv

from lerobot_dough.cli import main as cli_main


def test_train_then_evaluate(toy_root, tmp_path) -> None:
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
            "--k=3",
        ]
    )
    for name in ("world_model.pt", "diffusion.pt", "split.json", "prediction.png"):
        assert (out / name).is_file(), name
    for model in ("dynamics", "diffusion"):
        rows = list(csv.DictReader((out / f"losses_{model}.csv").read_text().splitlines()))
        assert [int(r["step"]) for r in rows] == [4, 8]
        assert all(float(r["test_loss"]) > 0 for r in rows)
        assert (out / f"losses_{model}.png").stat().st_size > 1000
    cli_main(["evaluate-model", "--repo_id=local/toy", f"--root={toy_root}", f"--models_dir={out}", "--k=3"])
    table = (out / "table_6_1.md").read_text()
    assert table.count("| U_theta") == 6  # 3 models x (all states, last state)
    rows = list(csv.DictReader((out / "table_6_1.csv").read_text().splitlines()))
    assert {r["model"] for r in rows} == {"none", "all", "outside_dough"}
    for r in rows:
        assert 0.0 <= float(r["min"]) <= float(r["mean"]) <= float(r["max"]) <= 1.0
