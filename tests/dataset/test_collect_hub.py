"""A tiny scripted collection in the simulator, merged from a shard, then the Hub card (everything but upload)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from huggingface_hub import DatasetCard, HfApi
from huggingface_hub import constants as hub_constants

from lerobot_dough.constants import DONE, OBS_IOU, REWARD
from lerobot_dough.dataset.collect import CollectConfig, collect
from lerobot_dough.dataset.hub import (
    CARD_FILE,
    HISTOGRAM_FILE,
    UPLOAD_PATTERNS,
    build_card,
    push_dough_dataset,
)
from lerobot_dough.dataset.loading import load_dough_dataset
from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
from lerobot_dough.dataset.splits import load_splits


def skeleton(text: str) -> list[str]:
    """A card's headings and table header rows: what any card of one generator shares."""
    lines = text.splitlines()
    return [
        line
        for i, line in enumerate(lines)
        if line.startswith("#") or (i + 1 < len(lines) and lines[i + 1].startswith(("| ---", "|---")))
    ]


def test_collect_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="preset"):
        CollectConfig(preset="huge")
    with pytest.raises(ValueError, match="unknown goal"):
        CollectConfig(goals=("block", "donut"))
    with pytest.raises(ValueError, match="workers"):
        CollectConfig(workers=0)
    assert CollectConfig(preset="thesis").sessions * 5 == 120


def test_tiny_collect_then_card_and_push(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = tmp_path / "ds"
    cfg = CollectConfig(repo_id="local/tiny", root=str(root), goals=("block", "dent"), max_steps=2, workers=1)
    collect(cfg)
    ds = load_dough_dataset("local/tiny", root=root)
    assert ds.num_episodes == 2 and ds.meta.episodes[1]["tasks"] == ["dent"]
    cols = ds.hf_dataset.select_columns([REWARD, OBS_IOU, DONE, "episode_index"]).with_format("numpy")[:]
    reward, iou, done = (np.asarray(cols[k]).reshape(-1) for k in (REWARD, OBS_IOU, DONE))
    assert 4 <= len(reward) <= 6 and done.sum() == 2
    # IoU(s_t) of each frame is the previous transition's reward within an episode.
    ep = np.asarray(cols["episode_index"]).reshape(-1)
    same = ep[1:] == ep[:-1]
    np.testing.assert_allclose(iou[1:][same], reward[:-1][same], atol=1e-6)
    assert np.all((reward >= 0) & (reward <= 1))
    sidecar = [json.loads(s) for s in (root / EPISODES_SIDECAR).read_text().splitlines()]
    assert [s["task"] for s in sidecar] == ["block", "dent"] and "goal_x_offset" in sidecar[0]["meta"]
    assert sorted(load_splits(root)["train"] + load_splits(root)["test"]) == [0, 1]
    # The card is written locally by the collection itself (no push asked for).
    local_card = DatasetCard.load(root / CARD_FILE)
    assert local_card.data.task_categories == ["robotics"] and "LeRobot" in local_card.data.tags
    assert "Reward distribution" in local_card.text and "episodes: 2, transitions:" in local_card.text
    # The committed example (docs/examples/make_examples.py) is this generator's card.
    example = (Path(__file__).parents[2] / "docs" / "examples" / "dataset_card.md").read_text()
    assert skeleton(example) == skeleton(local_card.content)

    card = build_card(ds)
    text = str(card)
    assert (root / HISTOGRAM_FILE).stat().st_size > 1000
    for needle in (
        "observation.goal",
        "next.reward",
        "`dent`",
        "Reward distribution",
        HISTOGRAM_FILE,
        "LeRobot",
    ):
        assert needle in text
    assert DatasetCard(text).data.task_categories == ["robotics"]

    # Online with a token whose user owns the namespace: the pre-flight check passes without the network.
    monkeypatch.setattr(hub_constants, "HF_HUB_OFFLINE", False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    monkeypatch.setenv("HF_TOKEN", "hf_test_token")
    monkeypatch.setattr(HfApi, "whoami", lambda self, token=None, cache=False: {"name": "someone"})
    calls: dict[str, dict] = {}
    monkeypatch.setattr(HfApi, "create_repo", lambda self, **kw: calls.setdefault("create_repo", kw))
    monkeypatch.setattr(HfApi, "upload_folder", lambda self, **kw: calls.setdefault("upload_folder", kw))
    monkeypatch.setattr(HfApi, "create_tag", lambda self, *a, **kw: calls.setdefault("create_tag", kw))
    monkeypatch.setattr(HfApi, "delete_tag", lambda self, *a, **kw: None)
    monkeypatch.setattr(
        DatasetCard, "push_to_hub", lambda self, **kw: calls.setdefault("card", {"text": str(self), **kw})
    )
    push_dough_dataset(ds, "someone/dough_tiny", private=True)
    assert calls["create_repo"] == {
        "repo_id": "someone/dough_tiny",
        "private": True,
        "repo_type": "dataset",
        "exist_ok": True,
    }
    assert (
        calls["upload_folder"]["folder_path"] == root
        and calls["upload_folder"]["allow_patterns"] == UPLOAD_PATTERNS
    )
    assert "Reward distribution" in calls["card"]["text"] and calls["card"]["repo_id"] == "someone/dough_tiny"
    assert (root / "README.md").read_text().startswith("---")
