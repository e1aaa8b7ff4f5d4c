"""The experiment's settings tree: each stage's own config class, nested as LeRobot's ``TrainPipelineConfig``
nests its parts, with the few settings that belong to the experiment itself at the top.

A preset is ``configs/experiment/<name>.yaml``: ``preset: <name>`` and this tree under ``settings:``; one value is
changed on the command line with its path, e.g. ``--settings.train.steps=500`` or
``--settings.train.policy.discount=0.95``. The fields that the experiment fills in itself (datasets, folders,
seeds, the device, the encoder sizes that follow the policy) are listed in :data:`SET_BY_EXPERIMENT`; a preset
that sets one is refused, so that every value a preset holds reaches its stage.
"""

from __future__ import annotations

from collections.abc import Iterator, MutableMapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from lerobot_dough.augment.generate import AugmentConfig
from lerobot_dough.augment.train_models import TrainWorldModelConfig
from lerobot_dough.dataset.collect import CollectConfig
from lerobot_dough.experiment.evaluate import EvaluateConfig
from lerobot_dough.experiment.rounds import RoundsSettings
from lerobot_dough.experiment.variants import VARIANTS
from lerobot_dough.planning.spec import PLANNER_KINDS
from lerobot_dough.training.fast_train import FastTrainConfig
from lerobot_dough.training.pretrain import PretrainConfig

#: Fields of the stages' configs that the experiment sets itself, by section (``train.policy``: the IQL policy
#: of ``train``). The device of every stage is ``train.policy.device``, as in ``lerobot-train``.
SET_BY_EXPERIMENT: dict[str, tuple[str, ...]] = {
    "collect": ("repo_id", "root", "workers", "seed", "push_to_hub", "private"),
    # the test episodes are D_src's split file's, so a fallback test_fraction would never apply
    "world_models": (
        "repo_id",
        "root",
        "output_dir",
        "which",
        "test_episodes",
        "test_fraction",
        "device",
        "seed",
    ),
    "augment": (
        "source_repo_id",
        "output_repo_id",
        "source_root",
        "output_root",
        "method",
        "factor",
        "seed",
        "episodes",
        "models_dir",
        "device",
        "workers",
        "shard_index",
        "num_shards",
        "merge_only",
        "push_to_hub",
    ),
    "pretrain": (
        "dataset",
        "output_dir",
        "feature_dim",
        "channels",
        "goal_hidden_dim",
        "downsample",
        "device",
        "seed",
    ),
    "train": (
        "dataset",
        "extra_datasets",
        "output_dir",
        "log_freq",
        "test_episodes",
        "seed",
        "cache_dir",
        "resume",
    ),
    "train.policy": ("pretrained_encoder_path",),
    "evaluate": (
        "policies",
        "random_repo_id",
        "random_root",
        "output_dir",
        "workers",
        "task_set",  # the experiment evaluates both task sets of the split
        "robot",
        "confirm_start",
        "update_model_cards",
        "gifs",
    ),
}


@dataclass
class ExperimentSettings:
    """The sizes and settings of one experiment: the ``settings:`` of ``configs/experiment/<preset>.yaml``."""

    #: Measured or expected run time, shown in the log and the report.
    expected_time: str = ""
    #: Dataset variants of Table 5.1 an IQL policy is trained on: src | crop1 | crop3 | crop9 | model1 | model3 |
    #: model9 | all.
    variants: tuple[str, ...] = ("src",)
    #: D_all = D_crop_F + D_model_F with this F.
    all_factor: int = 9
    #: Training seeds of every IQL variant and of the BC baseline: the report gives their mean and 95 per cent
    #: confidence interval.
    seeds: tuple[int, ...] = (0,)
    #: "src": one encoder, pre-trained on D_src's training episodes, for every variant; "each": one per variant.
    pretrain_on: str = "each"
    #: Steps of the goal-conditioned BC baseline, IQL's actor with beta = 0 on ``train``'s settings (0 = none).
    bc_steps: int = 0
    #: Steps of stock ACT via lerobot-train (0 = none).
    act_steps: int = 0
    #: The thesis's own data: IQL and BC (iql_game, bc_game) also trained on D_src's game sessions alone (its
    #: training episodes without the practice episodes), on an encoder pre-trained on those episodes only
    #: (stage pretrain_game).
    game_only: bool = False
    #: Single-task policies (thesis 8.1) for these of ``variants`` (e.g. [src, model1]; none: no single-task
    #: runs): per task, IQL on that task's practice episodes (and their augmented copies), on the variant's
    #: encoder, evaluated on that task only next to the variant's multi-task runs.
    single_task_variants: tuple[str, ...] = ()
    #: The tasks of the single-task policies (default: all 8 of Table 6.2).
    single_task_tasks: tuple[str, ...] = ()
    #: Reference planners evaluated next to the policies (docs/planning.md): ``oracle`` (CEM on copies of the
    #: simulator, the ceiling) and ``wm_mpc`` (the same search on this run's U_theta, from images alone), each
    #: optionally with its ``--policies`` options, e.g. ``oracle:budget=4x1x1``.
    planners: tuple[str, ...] = ()
    #: Attempts per held-out variant (the split has 4 variants of each task, so 1 gives 4 attempts per task);
    #: 0: ``evaluate.n_attempts``, as on the practised tasks.
    heldout_attempts: int = 0
    #: Which of ``planners`` (by kind) are evaluated on the held-out variants too; the rest on the practised
    #: tasks only (a planner's decisions cost seconds, a policy's milliseconds).
    heldout_planners: tuple[str, ...] = ("oracle", "wm_mpc")
    #: D_src: `lerobot-dough collect`'s settings (see `lerobot-dough collect --help`).
    collect: CollectConfig = field(default_factory=CollectConfig)
    #: U_theta and U_psi: `lerobot-dough train-world-model`'s settings (``which`` follows augment.reproject).
    world_models: TrainWorldModelConfig = field(default_factory=TrainWorldModelConfig)
    #: f_crop and f_model: `lerobot-dough augment`'s settings (method and factor follow the variants).
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    #: The contrastive encoder: `lerobot-dough pretrain`'s settings (its sizes follow train.policy).
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    #: Every IQL run: `lerobot-dough train`'s settings, the IQL policy under ``policy``; a frozen encoder
    #: (policy.freeze_encoder) trains on features cached once for all runs.
    train: FastTrainConfig = field(default_factory=FastTrainConfig)
    #: `lerobot-dough evaluate`'s settings; ``seed`` is the first start-state seed (plus --seed), far from every
    #: seed collection and training use.
    evaluate: EvaluateConfig = field(default_factory=EvaluateConfig)
    #: Correction rounds (DAgger) and their more-data control, after the main runs (docs/rounds.md).
    rounds: RoundsSettings = field(default_factory=RoundsSettings)

    def __post_init__(self) -> None:
        if unknown := [v for v in self.variants if v not in VARIANTS]:
            raise ValueError(f"variants {unknown} are not among {list(VARIANTS)}")
        if unknown := [v for v in self.single_task_variants if v not in self.variants]:
            raise ValueError(
                f"single_task_variants {unknown} are not among the variants {list(self.variants)}"
            )
        from lerobot_dough.envs.tasks import EVAL_TASKS

        if unknown := [t for t in self.single_task_tasks if t not in EVAL_TASKS]:
            raise ValueError(f"single_task_tasks {unknown} are not among the tasks {list(EVAL_TASKS)}")
        if self.pretrain_on not in ("src", "each"):
            raise ValueError(f"pretrain_on must be 'src' or 'each', got {self.pretrain_on!r}")
        if self.augment.reproject not in ("none", "all", "outside_dough"):
            raise ValueError(
                f"augment.reproject must be none | all | outside_dough, got {self.augment.reproject!r}"
            )
        if unknown := [p for p in self.planners if p.split(":")[0] not in PLANNER_KINDS]:
            raise ValueError(f"planners {unknown} are not among {list(PLANNER_KINDS)}")
        if self.heldout_attempts < 0:
            raise ValueError(f"heldout_attempts must be >= 0, got {self.heldout_attempts}")
        if unknown := [p for p in self.heldout_planners if p not in PLANNER_KINDS]:
            raise ValueError(f"heldout_planners {unknown} are not among {list(PLANNER_KINDS)}")
        if self.rounds.k and self.rounds.variant not in self.variants:
            raise ValueError(
                f"rounds.variant {self.rounds.variant!r} is not among the variants {list(self.variants)}"
            )
        for section, names in SET_BY_EXPERIMENT.items():
            config = self
            for part in section.split("."):
                config = getattr(config, part)
            if set_here := [n for n in names if getattr(config, n) != _default(type(config), n)]:
                raise ValueError(
                    f"{section}.{set_here[0]} is set by the experiment itself (its datasets, folders, seeds and "
                    f"device); leave it out of the preset"
                )

    @property
    def device(self) -> str:
        """The torch device of every stage: the policy's, as in ``lerobot-train``."""
        return str(self.train.policy.device)


def _default(cls: type, name: str) -> Any:
    (f,) = [f for f in fields(cls) if f.name == name]
    return f.default_factory() if f.default is MISSING else f.default  # type: ignore[misc]


def resume_settings(preset: str, seed: int, settings: ExperimentSettings) -> dict[str, Any]:
    """What the stage records depend on: the tree and the seed. Not the variants (a subset run's records serve
    the full run), the device, the expected time or the fields the experiment sets itself (at their defaults)."""
    import draccus

    from lerobot_dough.utils.resume import as_record

    tree = as_record(draccus.encode(settings))
    for key in ("variants", "expected_time"):
        del tree[key]
    del tree["train"]["policy"]["device"]
    for section, names in SET_BY_EXPERIMENT.items():
        node = tree
        for part in section.split("."):
            node = node[part]
        for name in names:
            del node[name]
    return {"preset": preset, "seed": seed, **tree}


def load_preset(name: str) -> ExperimentSettings:
    """configs/experiment/<name>.yaml: ``preset: <name>`` and the tree under ``settings:``."""
    from lerobot_dough.utils.configs import config_file, decode_config, read_config
    from lerobot_dough.utils.errors import DoughUserError

    path = config_file("experiment", name)
    data = read_config(path)
    if (
        set(data) != {"preset", "settings"}
        or data["preset"] != name
        or not isinstance(data["settings"], dict)
    ):
        raise DoughUserError(f"{path} must hold 'preset: {name}' and a 'settings:' mapping, nothing else")
    return decode_config(ExperimentSettings, data["settings"], path)


class Presets(MutableMapping[str, ExperimentSettings]):
    """The experiment presets by name (configs/experiment/*.yaml), each read when first asked for."""

    def __init__(self) -> None:
        from lerobot_dough.utils.configs import config_names

        self._names = config_names("experiment")
        self._loaded: dict[str, ExperimentSettings] = {}

    def __getitem__(self, name: str) -> ExperimentSettings:
        if name not in self._loaded:
            if name not in self._names:
                raise KeyError(name)
            self._loaded[name] = load_preset(name)
        return self._loaded[name]

    def __setitem__(self, name: str, settings: ExperimentSettings) -> None:  # a test's own preset
        self._names = sorted({*self._names, name})
        self._loaded[name] = settings

    def __delitem__(self, name: str) -> None:
        self._names.remove(name)
        self._loaded.pop(name, None)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._names))

    def __len__(self) -> int:
        return len(self._names)


#: The experiment presets, by name: configs/experiment/*.yaml (quick, single_task, study, thesis).
PRESETS: Presets = Presets()
