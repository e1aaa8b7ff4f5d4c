"""Sources by name: ``NAME=PATH`` entries (``lerobot-dough evaluate --policies``) and the record command's kinds.

PATH is a LeRobot ``pretrained_model`` folder, ``random`` (pi_random: needs the dataset it samples from),
``scripted`` (the tasks' reference scripts), ``oracle[:OPTIONS]`` or ``wm_mpc:MODELS_DIR[:OPTIONS]`` (the planners,
``planning.spec``).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lerobot_dough.envs.episode import ActionSource, ReferenceScript
from lerobot_dough.planning.spec import ORACLE, PlannerSpec, make_planner
from lerobot_dough.utils.errors import DoughUserError

RANDOM = "random"
SCRIPTED = "scripted"


@dataclass
class SourceSpec:
    """``name=path`` on the command line (see the module docstring)."""

    name: str
    path: str

    @classmethod
    def parse(cls, text: str) -> SourceSpec:
        name, sep, path = text.partition("=")
        if not sep or not name or not path:
            raise ValueError(
                "a policy is given as NAME=PATH (PATH = checkpoint dir, 'random', 'scripted', 'oracle' or "
                "'wm_mpc:MODELS_DIR'), got "
                f"{text!r}"
            )
        return cls(name=name.strip(), path=path.strip())


def random_seed(name: str, seed: int) -> int:
    """pi_random's stream seed for the entry ``name`` at ``seed``: salted by the name, so that two pi_random
    entries (seeds of the baseline) draw different actions."""
    return int(np.random.SeedSequence([seed, zlib.crc32(name.encode())]).generate_state(1)[0])


def make_source(
    spec: SourceSpec, random_source: tuple[str, str] | None = None, seed: int = 0
) -> ActionSource:
    """The source ``spec`` names. pi_random samples from ``random_source`` = (repo id, root); its stream is seeded
    by ``seed`` and the entry's name (two pi_random entries, seeds of the baseline, draw different actions)."""
    from lerobot.utils.import_utils import register_third_party_plugins

    # As LeRobot's own scripts do: plug-in policy types (ours included) register on import.
    register_third_party_plugins()
    if spec.path == RANDOM:
        from lerobot_dough.sources.random import DatasetRandom

        if random_source is None:
            raise ValueError(
                "pi_random samples actions from a dataset: give --random_repo_id and --random_root"
            )
        return DatasetRandom.from_dataset(*random_source, seed=random_seed(spec.name, seed), name=spec.name)
    if spec.path == SCRIPTED:
        return ReferenceScript(name=spec.name)
    if PlannerSpec.is_planner(spec.path):
        return make_planner(spec.name, spec.path)  # type: ignore[return-value]
    from lerobot_dough.sources.checkpoint import Checkpoint

    return Checkpoint(Path(spec.path), name=spec.name)


def make_proposer(path: str | Path) -> ActionSource:
    """Correction mode's proposer: a policy checkpoint or ``wm_mpc:MODELS_DIR[:OPTIONS]`` (the oracle plans on
    the simulator's own state, which the game does not hand out)."""
    text = str(path)
    if PlannerSpec.is_planner(text):
        if PlannerSpec.parse(text).kind == ORACLE:
            raise DoughUserError(
                "the oracle plans on the simulator's own state, which the game does not hand out: propose with "
                "wm_mpc:MODELS_DIR or a policy checkpoint"
            )
        return make_planner("wm_mpc", text)  # type: ignore[return-value]
    from lerobot_dough.sources.checkpoint import Checkpoint

    return Checkpoint(text)
