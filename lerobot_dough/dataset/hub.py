"""Publishing dough datasets: a dataset card (schema, goals, reward, statistics, reward histogram) + LeRobot's push.

The card is LeRobot's own (``create_lerobot_dataset_card``) with our description filled in, so the Hub page keeps
the LeRobot badge/visualiser link and the ``meta/info.json`` block. Every command that writes a dataset
(``collect``, ``record``, ``play``, ``augment``) writes it to the folder's ``README.md``
(:func:`write_dataset_card`), as a push would. The histogram image is written to ``assets/reward_histogram.png``
inside the dataset folder, which ``push_to_hub`` uploads with the data.

A push is checked first (:func:`check_hub_push`: repo id, offline mode, token, the token's namespaces), so that a
command asked to push fails before it records anything, not after. A push that still fails after the work
(:class:`HubPushFailedError`) keeps the local result and names the command that pushes it later:
``lerobot-dough push`` for a dataset, ``hf upload`` for a policy checkpoint (:func:`push_policy_folder`).
:func:`check_training_push` is the same check for ``lerobot-train --policy.push_to_hub=true``, run from the
IQL config's hooks that ``lerobot-train`` calls before its first step.
"""

from __future__ import annotations

import logging
import os
import shlex
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from huggingface_hub import DatasetCard, HfApi, constants, get_token
from huggingface_hub.utils import HFValidationError, validate_repo_id
from lerobot.datasets import LeRobotDataset
from lerobot.datasets.utils import create_lerobot_dataset_card

from lerobot_dough.constants import DONE, GOAL_NAMES, REWARD, SOURCE
from lerobot_dough.dataset.schema import SOURCE_NAMES, dough_features, validate_dough_dataset
from lerobot_dough.utils.errors import DoughUserError
from lerobot_dough.utils.files import write_text_atomic

logger = logging.getLogger(__name__)

HISTOGRAM_FILE = "assets/reward_histogram.png"
#: The dataset card inside the dataset folder (where the Hub shows it, and where LeRobot's push writes it).
CARD_FILE = "README.md"
#: What goes to the Hub: the LeRobot dataset files, the card and its image (never staging or lock files).
UPLOAD_PATTERNS = ["data/**", "meta/**", "videos/**", "assets/**", "README.md"]


def reward_statistics(ds: LeRobotDataset) -> dict[str, Any]:
    """Transition count, reward summary, near-zero share, final-IoU summary and the source mix."""
    cols = ds.hf_dataset.select_columns([REWARD, DONE, SOURCE, "episode_index"]).with_format("numpy")[:]
    reward = np.asarray(cols[REWARD], dtype=np.float64).reshape(-1)
    done = np.asarray(cols[DONE]).reshape(-1).astype(bool)
    transitions = reward[~done]  # the terminal frames repeat the last reward: not a transition
    final = reward[done]
    sources = np.asarray(cols[SOURCE]).reshape(-1)
    return {
        "episodes": int(ds.num_episodes),
        "frames": len(reward),
        "transitions": len(transitions),
        "reward_mean": float(transitions.mean()) if len(transitions) else 0.0,
        "reward_near_zero_share": float(np.mean(transitions < 0.05)) if len(transitions) else 0.0,
        "final_iou_mean": float(final.mean()) if len(final) else 0.0,
        "final_iou_share_0.6_0.85": float(np.mean((final >= 0.6) & (final <= 0.85))) if len(final) else 0.0,
        "sources": {SOURCE_NAMES.get(int(s), str(s)): int((sources == s).sum()) for s in np.unique(sources)},
        "_rewards": transitions,
    }


def reward_histogram(
    ds: LeRobotDataset, path: str | Path | None = None, bins: int = 20
) -> tuple[np.ndarray, Path]:
    """Plot the distribution of ``next.reward`` over transitions (thesis Fig. 5.2); returns (counts, path)."""
    stats = reward_statistics(ds)
    rewards = stats["_rewards"]
    counts, edges = np.histogram(rewards, bins=bins, range=(0.0, 1.0))
    path = Path(path) if path is not None else Path(ds.root) / HISTOGRAM_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.bar(edges[:-1], counts, width=np.diff(edges), align="edge", color="#4a9a5a", edgecolor="black")
    ax.set_xlabel("reward (IoU after the action)")
    ax.set_ylabel("transitions")
    ax.set_title(f"Reward distribution ({stats['transitions']} transitions)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return counts, path


def card_description(ds: LeRobotDataset) -> str:
    """The dough-specific part of the dataset card (Markdown)."""
    stats = reward_statistics(ds)
    features = dough_features(
        ds.meta.features["observation.image"]["shape"][0],
        ds.meta.features["observation.goal"]["shape"][0],
        ds.meta.features["observation.image"]["dtype"] == "video",
    )
    rows = "\n".join(
        f"| `{key}` | {ft['dtype']} | {tuple(ft['shape'])} | {', '.join(ft['names']) if ft.get('names') and key != 'observation.image' else ''} |"
        for key, ft in features.items()
    )
    sources = ", ".join(f"{name}: {count}" for name, count in stats["sources"].items())
    return f"""Learned robotic dough shaping: a side camera watches green dough on a table while a UR5 with a
Robotiq 3-Finger gripper presses, cuts and squeezes it into a goal shape. Actions are `<x, y, gamma, d>`:
normalised image coordinates of the end-effector target, orientation in {{-1, 0, 1}} (-90/0/+90 degrees) and
opening (0 closed, 1 open).

### Goals
The task string names the goal: {", ".join(f"`{g}`" for g in GOAL_NAMES)} (played in this order in a session;
each goal is one episode, placed at a random x offset). `observation.goal` is the goal's relief vector: the
target height above the table line per image column, as a fraction of the image height.

### Reward
`next.reward` is the IoU between the dough mask of the next image (HSV threshold, morphological opening,
small components removed) and the rasterised goal; `observation.iou` is the IoU of the current image, so the
relative reward IoU(s_t+1) - IoU(s_t) is `next.reward - observation.iou`. Every episode ends with a terminal
frame (final image, hold action, `next.done = true`).

### Schema
| column | dtype | shape | names |
|---|---|---|---|
{rows}

`source` codes: {", ".join(f"{code} = {name}" for code, name in SOURCE_NAMES.items())}.

### Statistics
- episodes: {stats["episodes"]}, transitions: {stats["transitions"]} (frames incl. terminal: {stats["frames"]})
- mean reward: {stats["reward_mean"]:.3f}; rewards below 0.05: {100 * stats["reward_near_zero_share"]:.1f} %
- mean final IoU: {stats["final_iou_mean"]:.3f}; episodes ending with IoU in [0.6, 0.85]: {100 * stats["final_iou_share_0.6_0.85"]:.1f} %
- frames by source: {sources}

![Reward distribution]({HISTOGRAM_FILE})
"""


def build_card(
    ds: LeRobotDataset, repo_id: str | None = None, license: str = "apache-2.0", tags: list[str] | None = None
) -> DatasetCard:
    """The full card (LeRobot's template + our description); also writes the histogram image into the folder."""
    validate_dough_dataset(ds)
    reward_histogram(ds)
    return create_lerobot_dataset_card(
        tags=["dough", "deformable-objects", "offline-rl", *(tags or [])],
        dataset_info=ds.meta.info,
        license=license,
        repo_id=repo_id or ds.repo_id,
        dataset_description=card_description(ds),
    )


def write_dataset_card(
    ds: LeRobotDataset, repo_id: str | None = None, license: str = "apache-2.0", tags: list[str] | None = None
) -> Path:
    """Write the card (and its histogram image) into the dataset folder: ``README.md``, as a push would."""
    path = Path(ds.root) / CARD_FILE
    write_text_atomic(path, str(build_card(ds, repo_id, license, tags)))
    logger.info("dataset card: %s", path)
    return path


class HubPushError(DoughUserError):
    """A push to the Hub cannot work: the message names the setting to fix (checked before any work)."""


class HubPushFailedError(DoughUserError):
    """The work is done and kept locally, but its push failed; the message says how to push it later."""

    #: Not a bad flag (2): the command did its work, only the upload failed.
    exit_code = 1


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


def _offline() -> bool:
    # huggingface_hub reads HF_HUB_OFFLINE once, at import; a later change of the variable counts too.
    value = os.environ.get("HF_HUB_OFFLINE", "").strip().upper()
    return bool(constants.HF_HUB_OFFLINE) or value in {"1", "ON", "YES", "TRUE"}


def check_hub_push(repo_id: str, flag: str = "--repo_id", no_push: str = "leave out --push_to_hub") -> str:
    """Check that ``repo_id`` can be pushed to now; returns the token's user name, or raises :class:`HubPushError`.

    In this order: the repo id's form, offline mode (``HF_HUB_OFFLINE``), a token (``HF_TOKEN`` or the one
    ``hf auth login`` saved), then the Hub itself (``whoami``): the token is valid and ``repo_id``'s namespace is
    its user or one of its organisations. Only the last step uses the network. ``flag`` names the repo id's
    option in the messages, ``no_push`` the way to run without pushing.
    """
    lead = f"cannot push {repo_id!r} to the Hub"
    try:
        validate_repo_id(repo_id)
    except HFValidationError as err:
        raise HubPushError(f"{lead}: {flag} is not a Hub repo id ({err})") from None
    if "/" not in repo_id:
        raise HubPushError(f"{lead}: {flag} must be <user or organisation>/<name>")
    if _offline():
        raise HubPushError(f"{lead}: offline mode is on (HF_HUB_OFFLINE); unset it or {no_push}")
    token = get_token()
    if not token:
        raise HubPushError(
            f"{lead}: no Hugging Face token (set HF_TOKEN or run 'hf auth login'), or {no_push}"
        )
    try:
        who = HfApi(token=token).whoami(cache=True)  # once per process: the endpoint is rate-limited
    except Exception as err:
        status = getattr(getattr(err, "response", None), "status_code", None)
        if status == 401:
            raise HubPushError(f"{lead}: the Hub rejects the token (HF_TOKEN or the saved login)") from None
        raise HubPushError(
            f"{lead}: the Hub cannot be reached to check the token ({_first_line(err)})"
        ) from None
    user = str(who.get("name", ""))
    namespaces = {user, *(str(org.get("name", "")) for org in who.get("orgs", []) or [])}
    namespace = repo_id.split("/", 1)[0]
    if namespace not in namespaces:
        raise HubPushError(
            f"{lead}: the token belongs to {user!r}, who cannot write to {namespace!r} (choose {flag}="
            f"{user}/{repo_id.split('/', 1)[1]})"
        )
    return user


def push_dough_dataset(
    ds: LeRobotDataset,
    repo_id: str | None = None,
    private: bool = False,
    license: str = "apache-2.0",
    tags: list[str] | None = None,
    push_videos: bool = True,
) -> None:
    """Push a dough dataset with LeRobot's ``push_to_hub`` and our card (written locally to ``README.md`` too).

    Checks the push first (:func:`check_hub_push`); commands call that before their work as well.
    """
    check_hub_push(repo_id or ds.repo_id)
    if repo_id is not None and repo_id != ds.repo_id:
        ds = LeRobotDataset(repo_id, root=ds.root)  # push_to_hub uploads to the dataset's own repo id
    write_dataset_card(ds, ds.repo_id, license, tags)
    logger.info("pushing %s (%s) to the Hub", ds.root, "private" if private else "public")
    try:
        ds.push_to_hub(
            tags=["dough", "deformable-objects", "offline-rl", *(tags or [])],
            license=license,
            private=private,
            push_videos=push_videos,
            allow_patterns=UPLOAD_PATTERNS,
            dataset_description=card_description(ds),
        )
    except Exception as err:  # the dataset is complete on disk: say how to push it, not a traceback
        root = Path(ds.root).resolve()  # the line works from any folder
        later = ["lerobot-dough", "push", f"--repo_id={ds.repo_id}", f"--root={root}"]
        if private:
            later.append("--private=true")
        raise HubPushFailedError(
            f"pushing {ds.repo_id!r} to the Hub failed ({_first_line(err)}); the dataset is kept in {root}: "
            f"push it later with `{shlex.join(later)}`"
        ) from err


def push_policy_folder(repo_id: str, folder: str | Path, private: bool = False, card: Any = None) -> str:
    """Upload a saved policy (``.../pretrained_model``: config, weights, processors, model card) to ``repo_id``.

    ``card`` (a ``ModelCard`` or its text) replaces the folder's ``README.md`` on the Hub (the local one is
    kept). Returns the Hub URL of the commit. A failure raises :class:`HubPushFailedError` naming the
    ``hf upload`` line that pushes the same folder later (the checkpoint stays where it is).
    """
    folder = Path(folder)
    try:
        api = HfApi()
        api.create_repo(repo_id, repo_type="model", private=private, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix="dough-push-") as tmp:
            upload = folder
            if card is not None:
                upload = Path(tmp) / folder.name
                shutil.copytree(folder, upload)
                (upload / CARD_FILE).write_text(str(card), encoding="utf-8")
            info = api.upload_folder(
                repo_id=repo_id, folder_path=upload, repo_type="model", commit_message="Upload IQL policy"
            )
    except Exception as err:
        folder = folder.resolve()  # the line works from any folder
        later = [
            "hf",
            "upload",
            repo_id,
            str(folder),
            "--repo-type=model",
            *(["--private"] if private else []),
        ]
        raise HubPushFailedError(
            f"pushing the policy to {repo_id!r} failed ({_first_line(err)}); the checkpoint is kept in "
            f"{folder}: push it later with `{shlex.join(later)}`"
        ) from err
    return str(getattr(info, "commit_url", info))


#: How a trainer runs without pushing the policy.
POLICY_NO_PUSH = "pass --policy.push_to_hub=false"
#: ``sys.argv[0]``'s stem when the process is LeRobot's training script (console script or module file).
_LEROBOT_TRAIN = {"lerobot-train", "lerobot_train"}


def check_training_push(config: Any) -> None:
    """``lerobot-train``'s policy push (``--policy.push_to_hub``), checked before training instead of after it.

    LeRobot's trainer pushes after its last step whenever ``push_to_hub`` is set; the IQL config calls this
    from the hooks the trainer runs first (the optimiser preset, the feature check). It acts only in the
    ``lerobot-train`` process: ``lerobot-dough train`` checks its own push, and loading a checkpoint to run it
    pushes nothing. ``lerobot-train`` prints any exception as a traceback, so a refusal is printed here as the
    one ``error:`` line our commands print, and exits 2.
    """
    if not getattr(config, "push_to_hub", False) or Path(sys.argv[0]).stem not in _LEROBOT_TRAIN:
        return
    try:
        if not config.repo_id:
            raise HubPushError(
                f"--policy.push_to_hub=true needs --policy.repo_id=<user or organisation>/<name>, or "
                f"{POLICY_NO_PUSH}"
            )
        check_hub_push(config.repo_id, "--policy.repo_id", POLICY_NO_PUSH)
    except HubPushError as err:
        print(f"lerobot-train: error: {err}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
