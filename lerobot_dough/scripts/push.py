"""``lerobot-dough push``: push a local dough dataset to the Hub, with its card (docs/dataset.md, "Publishing").

What ``--push_to_hub=true`` does at the end of ``collect``, ``record`` and ``augment``, for a dataset made
without it or whose push failed (their error line names this command).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lerobot_dough.utils.cli import run_command
from lerobot_dough.utils.errors import DoughUserError


@dataclass
class PushConfig:
    #: Hub repo id to push to (``<user or organisation>/<name>``).
    repo_id: str = ""
    #: The local dataset folder; None = $HF_LEROBOT_HOME/<repo_id>.
    root: str | None = None
    #: Make the Hub dataset private (when the push creates it).
    private: bool = False
    #: Upload the videos/ folder too.
    push_videos: bool = True


def push(cfg: PushConfig) -> Path:
    """Check the push, check the dataset, push it; returns the dataset folder."""
    from lerobot.utils.constants import HF_LEROBOT_HOME

    from lerobot_dough.dataset.hub import check_hub_push, push_dough_dataset
    from lerobot_dough.dataset.loading import load_dough_dataset

    if not cfg.repo_id:
        raise DoughUserError("--repo_id is required: the Hub repo (<user or organisation>/<name>) to push to")
    check_hub_push(cfg.repo_id)  # before reading the dataset: a push that cannot work says so at once
    root = Path(cfg.root) if cfg.root is not None else HF_LEROBOT_HOME / cfg.repo_id
    dataset = load_dough_dataset(cfg.repo_id, root=root)  # checks the files and the dough schema
    push_dough_dataset(dataset, private=cfg.private, push_videos=cfg.push_videos)
    return root


def main(argv: list[str] | None = None) -> None:
    run_command(PushConfig, push, argv)


if __name__ == "__main__":
    main()
