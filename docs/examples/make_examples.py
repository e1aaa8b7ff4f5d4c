"""Regenerate the example cards in this folder with the package's own code (nothing here is written by hand).

    .venv/bin/python docs/examples/make_examples.py

In a temporary folder: a small scripted collection (``lerobot-dough collect``'s quick preset on the fast
simulator: one session of the five goals), a few hundred IQL steps with the fast trainer and a short evaluation
(two tasks, one attempt, next to pi_random) that writes its table into the checkpoint's card. The dataset's
``README.md`` becomes ``dataset_card.md`` (with the histogram it shows, ``assets/reward_histogram.png``), the
checkpoint's becomes ``model_card.md``. The numbers are those of a tiny run, not of a trained policy. It took
6.5 minutes on a shared two-core CPU.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        # Offline, and a private LeRobot home: nothing is looked up on or written to the Hub or the user's home.
        os.environ.update(
            HF_HUB_OFFLINE="1", HF_LEROBOT_HOME=str(Path(tmp) / "lerobot_home"), MPLBACKEND="Agg"
        )
        os.chdir(tmp)  # relative paths, as a user types them, are what the cards show
        from lerobot_dough.dataset.collect import CollectConfig, collect
        from lerobot_dough.experiment.evaluate import EvaluateConfig, evaluate
        from lerobot_dough.policies.iql.configuration_iql import IQLConfig
        from lerobot_dough.training.data import FastDatasetConfig
        from lerobot_dough.training.fast_train import FastTrainConfig, train

        data = Path("outputs/data/dough_src")
        collect(CollectConfig(repo_id="local/dough_src", root=str(data), preset="quick", workers=1))
        checkpoint = train(
            FastTrainConfig(
                dataset=FastDatasetConfig(repo_id="local/dough_src", root=str(data)),
                policy=IQLConfig(device="cpu", relief_input=True),
                output_dir="outputs/train/iql",
                steps=300,
                batch_size=32,
                log_freq=100,
                eval_freq=0,
            )
        )
        checkpoint = Path(checkpoint)
        if checkpoint.is_absolute():
            checkpoint = checkpoint.relative_to(Path.cwd().resolve())
        model = checkpoint / "pretrained_model"
        evaluate(
            EvaluateConfig(
                policies=[f"iql={model}", "random=random"],
                tasks=["place_r", "dent"],
                n_attempts=1,
                random_repo_id="local/dough_src",
                random_root=str(data),
                output_dir=Path("outputs/evaluate"),
                save_gifs=False,
                workers=1,
                fidelity="fast",
                update_model_cards=True,
            )
        )
        (HERE / "assets").mkdir(exist_ok=True)
        shutil.copyfile(data / "README.md", HERE / "dataset_card.md")
        shutil.copyfile(data / "assets" / "reward_histogram.png", HERE / "assets" / "reward_histogram.png")
        shutil.copyfile(model / "README.md", HERE / "model_card.md")
    print(f"wrote {HERE / 'dataset_card.md'} and {HERE / 'model_card.md'}", file=sys.stderr)


if __name__ == "__main__":
    main()
