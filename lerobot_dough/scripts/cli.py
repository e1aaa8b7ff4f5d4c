"""The ``lerobot-dough`` console script.

``lerobot-dough <command> [--key=value ...]``: each command is a draccus-parsed dataclass config, exactly like
LeRobot's own scripts, and ``lerobot-dough <command> --help`` lists its options. Commands are imported lazily
so that ``lerobot-dough --help`` stays fast.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass


@dataclass(frozen=True)
class Command:
    #: The command's module in ``lerobot_dough.scripts``, exposing ``main(argv: list[str] | None = None) -> None``.
    module: str
    #: One line for ``lerobot-dough --help``.
    help: str
    #: Name of the dataclass in ``module`` that ``main`` parses with draccus (its fields are the options).
    config: str

    def config_class(self) -> type:
        """The command's config dataclass (imports its module)."""
        return getattr(importlib.import_module(self.module), self.config)  # type: ignore[no-any-return]


#: command name -> its module, summary and config class
COMMANDS: dict[str, Command] = {
    "collect": Command(
        "lerobot_dough.scripts.collect",
        "Record scripted demonstrations in the simulated cell.",
        config="CollectConfig",
    ),
    "import-arrays": Command(
        "lerobot_dough.scripts.import_arrays",
        "A LeRobot dataset from offline-RL arrays (.npz: observations, actions, rewards, terminals).",
        config="ImportArraysConfig",
    ),
    "label": Command(
        "lerobot_dough.scripts.label",
        "A dough dataset (goal, reward, done, policy image) from a LeRobot dataset of the cell.",
        config="LabelConfig",
    ),
    "augment": Command(
        "lerobot_dough.scripts.augment",
        "Turn a dough dataset into an augmented one (crop/model).",
        config="AugmentConfig",
    ),
    "train-world-model": Command(
        "lerobot_dough.scripts.train_world_model",
        "Train the dynamics U-Net and the re-projection diffusion model.",
        config="TrainWorldModelConfig",
    ),
    "evaluate-model": Command(
        "lerobot_dough.scripts.evaluate_model",
        "Thesis Table 6.1: IoU of predicted vs. true test trajectories.",
        config="EvaluateModelConfig",
    ),
    "pretrain": Command(
        "lerobot_dough.scripts.pretrain",
        "Contrastive pre-training of the IQL encoder.",
        config="PretrainConfig",
    ),
    "train": Command(
        "lerobot_dough.scripts.train",
        "Fast IQL training on a small offline dataset.",
        config="FastTrainConfig",
    ),
    "evaluate": Command(
        "lerobot_dough.scripts.evaluate",
        "Run policies on the 8 evaluation tasks (Tables 6.3/6.4).",
        config="EvaluateConfig",
    ),
    "experiment": Command(
        "lerobot_dough.scripts.experiment",
        "The thesis's whole protocol as one command.",
        config="ExperimentConfig",
    ),
    "compare": Command(
        "lerobot_dough.scripts.compare",
        "Paired differences (b - a) of two evaluations on the same start states.",
        config="CompareConfig",
    ),
    "correct": Command(
        "lerobot_dough.scripts.correct",
        "A correction round (DAgger) joined to D_src as a new dataset.",
        config="CorrectConfig",
    ),
    "play": Command(
        "lerobot_dough.scripts.play",
        "Start the gamified web UI and record.",
        config="PlayConfig",
    ),
    "survey-report": Command(
        "lerobot_dough.scripts.survey_report",
        "SUS / NASA-TLX scores and figures.",
        config="SurveyReportConfig",
    ),
    "record": Command(
        "lerobot_dough.scripts.record", "Record dough-schema episodes from a robot.", config="RecordConfig"
    ),
    "push": Command(
        "lerobot_dough.scripts.push",
        "Push a local dough dataset to the Hugging Face Hub.",
        config="PushConfig",
    ),
    "calibrate": Command(
        "lerobot_dough.scripts.calibrate", "AprilTag camera-to-base calibration.", config="CalibrateConfig"
    ),
    "sim-info": Command(
        "lerobot_dough.scripts.sim_info",
        "Print the simulated cell's parameters and render a preview.",
        config="SimInfoConfig",
    ),
}


def _usage() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = [
        "usage: lerobot-dough <command> [--option=value ...]",
        "",
        "Learned robotic dough shaping on LeRobot. Commands:",
    ]
    lines += [f"  {name:<{width}}  {cmd.help}" for name, cmd in COMMANDS.items()]
    lines += ["", "Run 'lerobot-dough <command> --help' for the options of one command."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(_usage())
        return
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"lerobot-dough: unknown command {name!r}.\n\n{_usage()}", file=sys.stderr)
        raise SystemExit(2)
    module = importlib.import_module(COMMANDS[name].module)
    sys.argv = [f"lerobot-dough {name}", *rest]  # draccus reads the program name from argv[0]
    module.main(rest)


if __name__ == "__main__":
    main()
