"""The model card of a dough IQL checkpoint: ``README.md`` next to ``config.json`` in every ``pretrained_model``.

LeRobot writes a model card only when it pushes (``PreTrainedPolicy.push_model_to_hub`` ->
``generate_model_card``), from a generic template that lists every dataset column as an input and shows
``lerobot-rollout --robot.port`` placeholders. ``IQLPolicy`` overrides both ends: ``generate_model_card`` (the
push) and ``_save_pretrained`` (every checkpoint either trainer writes) build this card from
``model_card_template.md``:

- what the policy expects: its input features from its config, without the bookkeeping columns it does not read
  (``NON_INPUT_KEYS``) and with the ones its pre-processor derives (``observation.relief``) named as such;
- the dataset(s) it was trained on: from the dataset metadata LeRobot's ``make_policy`` hands the policy, or
  from the training config saved beside it (``train_config.json`` of ``lerobot-train``,
  ``fast_train_config.json`` of ``lerobot-dough train``);
- its evaluation tables, when ``lerobot-dough evaluate --update_model_cards=true`` (the experiment does) stored
  them for these very weights (``dough_evaluation.json``, keyed by the weights' SHA-256; one table per split and
  task set: the practised tasks, the held-out variants with a task's row the mean over its variants), else
  "none yet";
- how to run it: ``lerobot-eval`` on the ``dough`` env, ``lerobot-dough evaluate`` and plain Python, with this
  checkpoint's path (or its Hub repo id on a push).
"""

from __future__ import annotations

import hashlib
import json
import logging
import shlex
from collections.abc import Sequence
from importlib.resources import files
from pathlib import Path
from typing import Any

from huggingface_hub import ModelCard, ModelCardData

from lerobot_dough.constants import ACTION, ACTION_NAMES, OBS_GOAL, OBS_IMAGE, OBS_RELIEF, OBS_STATE
from lerobot_dough.policies.iql.configuration_iql import NON_INPUT_KEYS, IQLConfig
from lerobot_dough.utils.files import write_json_atomic, write_text_atomic

logger = logging.getLogger(__name__)

#: The card, where LeRobot (and the Hub) look for it.
CARD_FILE = "README.md"
#: An evaluation of the checkpoint's weights, stored by ``lerobot-dough evaluate --update_model_cards=true``.
EVALUATION_FILE = "dough_evaluation.json"
#: Training configs the trainers save next to the weights (``lerobot-dough train`` writes its own before them).
TRAIN_CONFIG_FILES: tuple[str, ...] = ("fast_train_config.json", "train_config.json")
WEIGHTS_FILE = "model.safetensors"

#: What each dough input holds.
FEATURE_WHAT: dict[str, str] = {
    OBS_IMAGE: "camera image of the cell (RGB, square; the dough env and robots give it at this size)",
    OBS_STATE: "gripper state `<x, y, gamma, d>`: image x/y in [0, 1], orientation in {-1, 0, 1}, opening 0..1",
    OBS_GOAL: "goal relief: the goal's height above the table per image column, as a fraction of the image height",
    OBS_RELIEF: (
        "the saved pre-processor computes it from `observation.image` (the reward's dough mask) and "
        "`observation.goal`: the dough's relief, then the goal's"
    ),
}


def is_dough_policy(config: IQLConfig) -> bool:
    """A policy for the dough cell: image + goal inputs and ``<x, y, gamma, d>`` actions (the card is for those)."""
    return bool(config.dough_actions) and config.image_key == OBS_IMAGE and config.goal_key == OBS_GOAL


# --- what goes into the card ------------------------------------------------------------------------------------
def dataset_summary(meta: Any, episodes: Sequence[int] | None = None) -> dict[str, Any]:
    """The card's view of a ``LeRobotDatasetMetadata``: repo id, size, frame rate, goals (task strings), and the
    simulator fidelity it was collected at (None: not a ``collect`` dataset)."""
    tasks = meta.tasks
    return {
        "repo_id": str(meta.repo_id),
        "episodes": int(meta.total_episodes),
        "frames": int(meta.total_frames),
        "fps": int(meta.fps),
        "tasks": [str(t) for t in tasks.index] if tasks is not None else [],
        "selected": len(episodes) if episodes is not None else None,
        "fidelity": _collected_fidelity(Path(meta.root)) if getattr(meta, "root", None) else None,
    }


def _collected_fidelity(root: Path) -> str | None:
    from lerobot_dough.dataset.collect import MERGED_MARKER

    try:
        return json.loads((root / MERGED_MARKER).read_text()).get("fidelity")
    except (OSError, ValueError, AttributeError):
        return None


def card_fidelity(
    datasets: Sequence[dict[str, Any]], evaluations: Sequence[dict[str, Any]] = ()
) -> str | None:
    """The simulator fidelity the card's commands run at: its (first) evaluation table's, else the training
    data's (when all of it was collected at one), else None (the env's default)."""
    for evaluation in evaluations:
        if evaluation.get("tasks") and evaluation.get("fidelity"):
            return str(evaluation["fidelity"])
    found = {d.get("fidelity") for d in datasets}
    return str(found.pop()) if len(found) == 1 and None not in found else None


def _saved_training(directory: Path) -> dict[str, Any] | None:
    for name in TRAIN_CONFIG_FILES:
        path = directory / name
        if path.is_file():
            try:
                return {"trainer": name, **json.loads(path.read_text())}
            except (OSError, ValueError):
                logger.warning("could not read %s for the model card", path)
    return None


def datasets_from_training(train: dict[str, Any]) -> list[dict[str, Any]]:
    """The training datasets a saved training config names; sizes where the dataset folder is still there."""
    from lerobot.datasets import LeRobotDatasetMetadata

    out = []
    for data in [train.get("dataset") or {}, *(train.get("extra_datasets") or [])]:
        repo_id, root, episodes = data.get("repo_id"), data.get("root"), data.get("episodes")
        if not repo_id:
            continue
        summary: dict[str, Any] = {"repo_id": str(repo_id), "episodes": None, "tasks": [], "selected": None}
        if root and (Path(root) / "meta" / "info.json").is_file():
            try:
                summary = dataset_summary(LeRobotDatasetMetadata(repo_id, root=root), episodes)
            except Exception as err:  # a damaged or moved folder: the repo id still says which dataset
                logger.warning("model card: could not read the dataset at %s: %s", root, err)
        out.append(summary)
    return out


def _settings(config: IQLConfig, train: dict[str, Any] | None) -> list[tuple[str, str]]:
    encoder = (
        f"conv {list(config.encoder_channels)} -> {config.encoder_feature_dim} features, FiLM on the goal"
    )
    if config.pretrained_encoder_path:
        encoder += ", contrastively pre-trained" + (" (frozen)" if config.freeze_encoder else " (fine-tuned)")
    if config.policy_extraction == "ddpg_bc":
        extraction = f"DDPG+BC on IQL's critics (alpha {config.ddpg_bc_alpha})"
    else:
        extraction = f"AWR, beta {config.beta}" + (" (BC)" if config.beta == 0 else "")
    rows = [
        ("Expectile tau", str(config.expectile)),
        ("Policy extraction", extraction),
        ("Deadband", f"relative steps under {config.deadband} executed as 0" if config.deadband else "off"),
        ("Discount", str(config.discount)),
        ("Actions learned", "relative to the state" if config.uses_relative_actions else "absolute"),
        ("Reward", "IoU change" if config.relative_rewards else "IoU of the next state"),
        ("Encoder", encoder),
        ("Relief input", f"on ({config.relief_frame} frame)" if config.relief_input else "off"),
        ("Head layers", str(list(config.hidden_dims))),
    ]
    if train is not None:
        trainer = "lerobot-dough train" if train["trainer"] == TRAIN_CONFIG_FILES[0] else "lerobot-train"
        rows = [
            ("Trainer", f"`{trainer}`"),
            ("Training steps", str(train.get("steps"))),
            ("Batch size", str(train.get("batch_size"))),
            ("Seed", str(train.get("seed"))),
            *rows,
        ]
    return rows


def _features(config: IQLConfig) -> tuple[list[dict], list[dict], list[str], list[dict]]:
    """(inputs to supply, inputs the pre-processor derives, dataset columns not read, outputs) for the card."""

    def row(key: str, ft: Any, what: str) -> dict[str, Any]:
        return {"key": key, "type": ft.type.value, "shape": tuple(ft.shape), "what": what}

    inputs, derived, ignored = [], [], []
    for key, ft in (config.input_features or {}).items():
        if key in NON_INPUT_KEYS:
            ignored.append(key)
        elif key == OBS_RELIEF:
            derived.append(row(key, ft, FEATURE_WHAT[OBS_RELIEF]))
        else:
            inputs.append(row(key, ft, FEATURE_WHAT.get(key, "")))
    outputs = [
        row(ACTION, ft, f"`<{', '.join(ACTION_NAMES)}>`, absolute target")
        for key, ft in (config.output_features or {}).items()
        if key == ACTION
    ]
    return inputs, derived, ignored, outputs


def run_commands(config: IQLConfig, policy_path: str, fidelity: str | None = None) -> dict[str, str]:
    """The card's ``lerobot-eval``, ``lerobot-dough evaluate`` and Python lines for ``policy_path``, at the
    simulator ``fidelity`` of the card's table (:func:`card_fidelity`; None: the env's default)."""
    path = shlex.quote(policy_path)
    env_fidelity = f" --env.fidelity={fidelity}" if fidelity else ""
    lerobot_eval = (
        f"lerobot-eval --policy.path={path} --env.type=dough --env.task=dent{env_fidelity} \\\n"
        "  --eval.n_episodes=3 --eval.batch_size=1 --output_dir=outputs/eval/dent"
    )
    dough_evaluate = (
        f"lerobot-dough evaluate {shlex.quote(f'--policies=[iql={policy_path}]')} --n_attempts=3"
        f"{f' --fidelity={fidelity}' if fidelity else ''} \\\n"
        "  --output_dir=outputs/evaluate/iql"
    )
    python = "\n".join(
        [
            "import lerobot_dough.policies  # registers --policy.type=iql",
            "from lerobot.policies.factory import get_policy_class, make_pre_post_processors",
            "",
            f"path = {json.dumps(policy_path)}",  # double quotes, as the code style has them
            'policy = get_policy_class("iql").from_pretrained(path)',
            "preprocessor, postprocessor = make_pre_post_processors(policy.config, pretrained_path=path)",
        ]
    )
    return {"lerobot_eval": lerobot_eval, "dough_evaluate": dough_evaluate, "python": python}


# --- evaluations ------------------------------------------------------------------------------------------------
def weights_digest(directory: Path) -> str | None:
    """SHA-256 of the checkpoint's weights: an evaluation belongs to these exact weights."""
    path = Path(directory) / WEIGHTS_FILE
    if not path.is_file():
        return None
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def evaluation_record(
    results: Sequence[Any], policy: str, random_policies: Sequence[str], settings: dict[str, Any]
) -> dict[str, Any]:
    """What the card shows of an evaluation: per task the attempts and the mean last/best improvements of
    ``policy`` (and pi_random's last-state mean, from ``random_policies``). ``results``: ``AttemptResult``s."""
    from lerobot_dough.envs.task_variants import is_variant_id
    from lerobot_dough.reward.metrics import mean_table

    last, best = mean_table(results, "last"), mean_table(results, "best")
    randoms = [last[name] for name in random_policies if name in last]
    tasks: dict[str, dict[str, Any]] = {}
    for task, value in last.get(policy, {}).items():
        random = [r[task] for r in randoms if task in r]
        tasks[task] = {
            "attempts": sum(1 for r in results if r.policy == policy and r.task == task),
            "last": value,
            "best": best[policy][task],
            "random_last": sum(random) / len(random) if random else None,
        }
    if any(is_variant_id(task) for task in tasks):
        tasks = _per_base_task(tasks)
    return {"policy": policy, **settings, "tasks": tasks}


def _per_base_task(variants: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Held-out variants' rows as one row per task: attempts summed, each mean the mean over its variants
    (as the experiment's report's held-out columns)."""
    from lerobot_dough.envs.task_variants import base_task

    grouped: dict[str, list[dict[str, Any]]] = {}
    for task, row in variants.items():
        grouped.setdefault(base_task(task), []).append(row)

    def mean(rows: list[dict[str, Any]], key: str) -> float | None:
        values = [r[key] for r in rows if r.get(key) is not None]
        return sum(values) / len(values) if len(values) == len(rows) else None

    return {
        task: {
            "attempts": sum(r["attempts"] for r in rows),
            "variants": len(rows),
            "last": mean(rows, "last"),
            "best": mean(rows, "best"),
            "random_last": mean(rows, "random_last"),
        }
        for task, rows in grouped.items()
    }


#: How the card names an evaluation's task set.
_TASK_SET_WORDS: dict[str, str] = {
    "practised": "the 8 tasks at their start states",
    "heldout": "the held-out task variants (a task's row: the mean over its variants)",
}


def _evaluation_context(evaluation: dict[str, Any] | None) -> dict[str, Any] | None:
    if not evaluation or not evaluation.get("tasks"):
        return None
    task_set = _table_of(evaluation)[1]
    tasks = evaluation["tasks"]
    has_random = any(t.get("random_last") is not None for t in tasks.values())

    def fmt(value: float | None) -> str:
        return "" if value is None else f"{value:+.3f}"

    rows = [
        {
            "task": task,
            "attempts": t["attempts"],
            "last": fmt(t["last"]),
            "best": fmt(t["best"]),
            "random": fmt(t.get("random_last")),
        }
        for task, t in tasks.items()
    ]
    if len(tasks) > 1:
        mean = {k: sum(t[k] for t in tasks.values()) / len(tasks) for k in ("last", "best")}
        randoms = [t["random_last"] for t in tasks.values() if t.get("random_last") is not None]
        rows.append(
            {
                "task": "**mean**",
                "attempts": sum(t["attempts"] for t in tasks.values()),
                "last": fmt(mean["last"]),
                "best": fmt(mean["best"]),
                "random": fmt(sum(randoms) / len(randoms) if len(randoms) == len(tasks) else None),
            }
        )
    return {
        "n_attempts": evaluation.get("n_attempts"),
        "fidelity": evaluation.get("fidelity"),
        "seed": evaluation.get("seed"),
        "where": evaluation.get("where", "the simulated cell"),
        "what": _TASK_SET_WORDS.get(task_set, task_set),
        "split": evaluation.get("split"),
        "per": "variant" if task_set == "heldout" else "task",
        "has_random": has_random,
        "rows": rows,
    }


def stored_evaluations(directory: Path) -> list[dict[str, Any]]:
    """The evaluations stored for the weights now in ``directory``, one per split and task set (none if none,
    or if they were written for other weights)."""
    path = Path(directory) / EVALUATION_FILE
    if not path.is_file():
        return []
    try:
        stored = json.loads(path.read_text())
    except ValueError:
        logger.warning("model card: %s is damaged; shown as no evaluation", path)
        return []
    if stored.get("weights_sha256") != weights_digest(directory):
        return []  # written for weights saved here before
    # an older file holds one evaluation at its top level
    return list(stored["evaluations"]) if "evaluations" in stored else [stored]


def _table_of(evaluation: dict[str, Any]) -> tuple[Any, str]:
    """Which table an evaluation is: its split and task set (an older record: the practised tasks)."""
    return evaluation.get("split"), str(evaluation.get("task_set", "practised"))


# --- the card ---------------------------------------------------------------------------------------------------
def build_model_card(
    config: IQLConfig,
    policy_path: str,
    datasets: Sequence[dict[str, Any]] = (),
    train: dict[str, Any] | None = None,
    evaluations: Sequence[dict[str, Any]] = (),
    license: str | None = None,
    tags: Sequence[str] | None = None,
) -> ModelCard:
    """The dough IQL card (``model_card_template.md``), with LeRobot's card metadata (library, pipeline, tags)."""
    from lerobot import __version__ as lerobot_version

    from lerobot_dough.envs.tasks import EVAL_TASKS

    card_data = ModelCardData(
        license=license or config.license or "apache-2.0",
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=sorted({"robotics", "lerobot", "iql", "dough", "offline-rl", *(tags or config.tags or [])}),
        model_name="iql",
        datasets=[d["repo_id"] for d in datasets] or None,
    )
    inputs, derived, ignored, outputs = _features(config)
    template = (
        files("lerobot_dough.policies.iql").joinpath("model_card_template.md").read_text(encoding="utf-8")
    )
    card = ModelCard.from_template(
        card_data,
        template_str=template,
        model_name="iql",
        n_obs_steps=config.n_obs_steps,
        inputs=inputs,
        derived=derived,
        ignored=ignored,
        outputs=outputs,
        datasets=list(datasets),
        settings=_settings(config, train),
        lerobot_version=lerobot_version,
        evaluations=[c for c in map(_evaluation_context, evaluations) if c is not None],
        eval_tasks=list(EVAL_TASKS),
        **run_commands(config, policy_path, card_fidelity(datasets, evaluations)),
    )
    return card  # not ``card.validate()``: that asks the Hub (the push does it)


def write_model_card(
    directory: str | Path, config: IQLConfig | None = None, datasets: Sequence[dict[str, Any]] | None = None
) -> Path | None:
    """Write ``README.md`` into the checkpoint folder ``directory`` (None: not a dough policy, no card).

    The training config and the evaluation are read from the folder; ``datasets`` are used when the folder
    holds no training config yet (the trainers save it after the weights).
    """
    directory = Path(directory)
    if config is None:
        config = IQLConfig.from_pretrained(directory)
        config.resolve_action_mode()
    if not is_dough_policy(config):
        return None
    train = _saved_training(directory)
    if train is not None:
        datasets = datasets_from_training(train) or datasets
    card = build_model_card(
        config,
        policy_path=str(directory),
        datasets=datasets or (),
        train=train,
        evaluations=stored_evaluations(directory),
    )
    path = directory / CARD_FILE
    write_text_atomic(path, str(card))
    return path


def record_evaluation(directory: str | Path, evaluation: dict[str, Any]) -> Path | None:
    """Store ``evaluation`` (from :func:`evaluation_record`) for the weights in ``directory``; rewrite the card."""
    directory = Path(directory)
    kept = [e for e in stored_evaluations(directory) if _table_of(e) != _table_of(evaluation)]
    order = {"practised": 0, "heldout": 1}
    evaluations = sorted([*kept, evaluation], key=lambda e: order.get(_table_of(e)[1], 2))
    write_json_atomic(
        directory / EVALUATION_FILE,
        {"weights_sha256": weights_digest(directory), "evaluations": evaluations},
        indent=1,
    )
    return write_model_card(directory)
