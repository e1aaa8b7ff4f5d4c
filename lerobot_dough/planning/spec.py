"""The planners as ``lerobot-dough evaluate`` policies: ``NAME=oracle[:OPTIONS]``, ``NAME=wm_mpc:MODELS_DIR[:OPTIONS]``.

OPTIONS are ``:``-separated ``key=value`` pairs after the kind (and the models folder):

- ``budget=CxHxI``: candidates x horizon x iterations of the CEM (elites: a quarter of the candidates, at
  least 2);
- ``min_gain=G``: the plan must beat holding still by G (IoU) or the planner holds (oracle default 0: its
  outcomes are exact; world-model planner default 0.02);
- ``reproject=none|all|outside_dough`` and ``k=K`` (world-model planner only): U_psi re-projection of every
  predicted image, as f_model does (``diffusion.safetensors`` must be in the models folder).

Examples: ``oracle=oracle``, ``oracle=oracle:budget=8x2x2``, ``wm=wm_mpc:outputs/models``,
``wm=wm_mpc:outputs/models:budget=16x2x2:reproject=outside_dough:k=5``.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass, field, replace

from lerobot_dough.planning.cem import CEMConfig
from lerobot_dough.utils.errors import DoughUserError

ORACLE = "oracle"
WORLD_MODEL = "wm_mpc"
PLANNER_KINDS = (ORACLE, WORLD_MODEL)
_BUDGET = re.compile(r"^(\d+)x(\d+)x(\d+)$")
_OPTION = re.compile(r"^(budget|min_gain|reproject|k)=(.+)$")


def parse_budget(text: str, base: CEMConfig) -> CEMConfig:
    """``CxHxI`` -> ``base`` with that many candidates, horizon steps and iterations."""
    match = _BUDGET.match(text.strip())
    if not match:
        raise DoughUserError(
            f"a planning budget is CANDIDATESxHORIZONxITERATIONS (e.g. 24x3x2), got {text!r}"
        )
    c, h, i = (int(g) for g in match.groups())
    try:
        return replace(base, candidates=c, horizon=h, iterations=i, elites=max(2, c // 4)).validate()
    except ValueError as exc:
        raise DoughUserError(f"planning budget {text!r}: {exc}") from None


def _min_gain(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not value >= 0:
        raise DoughUserError(f"min_gain is an IoU gain >= 0, got {text!r}")
    return value


@dataclass(frozen=True)
class PlannerSpec:
    kind: str
    models_dir: str | None = None
    options: dict[str, str] = field(default_factory=dict)

    @staticmethod
    def is_planner(path: str) -> bool:
        return path.split(":", 1)[0] in PLANNER_KINDS

    @classmethod
    def parse(cls, path: str) -> PlannerSpec:
        kind, _, rest = path.partition(":")
        if kind not in PLANNER_KINDS:
            raise DoughUserError(f"unknown planner {kind!r}; choose one of {PLANNER_KINDS}")
        parts = rest.split(":") if rest else []
        options: dict[str, str] = {}
        while parts and _OPTION.match(parts[-1]):  # options come last; a folder name may hold a ':'
            key, value = _OPTION.match(parts.pop()).groups()  # type: ignore[union-attr]
            options[key] = value
        models_dir = ":".join(parts) or None
        if kind == ORACLE and models_dir is not None:
            raise DoughUserError(
                f"'oracle' takes only options (budget=CxHxI), got {rest!r}: it plans on the simulator itself"
            )
        if kind == WORLD_MODEL and models_dir is None:
            raise DoughUserError(
                "the world-model planner needs its models folder: wm_mpc:MODELS_DIR (world_model.safetensors inside)"
            )
        extra = set(options) - {"budget", "min_gain"}
        if kind == ORACLE and extra:
            raise DoughUserError(f"'oracle' has no option(s) {sorted(extra)}")
        return cls(kind=kind, models_dir=models_dir, options=options)


def make_planner(name: str, path: str) -> object:
    """The evaluation policy a planner spec names (see the module docstring).

    Its search draws from a stream seeded by ``name`` and restarted at every attempt, so results do not depend
    on which worker process runs which attempt.
    """
    spec = PlannerSpec.parse(path)
    seed = zlib.crc32(name.encode())
    gain = {"min_gain": _min_gain(spec.options["min_gain"])} if "min_gain" in spec.options else {}
    if spec.kind == ORACLE:
        from lerobot_dough.planning.oracle import ORACLE_BUDGET, SimulatorOracle

        budget = parse_budget(spec.options["budget"], ORACLE_BUDGET) if "budget" in spec.options else None
        return SimulatorOracle(name=name, config=budget, seed=seed, **gain)
    from lerobot_dough.planning.world_model_mpc import WORLD_MODEL_BUDGET, WorldModelPlanner

    budget = parse_budget(spec.options["budget"], WORLD_MODEL_BUDGET) if "budget" in spec.options else None
    k_text = spec.options.get("k", "10")
    if not k_text.isdigit():
        raise DoughUserError(f"the re-projection depth k must be a whole number, got {k_text!r}")
    reproject = spec.options.get("reproject", "none")
    try:
        return WorldModelPlanner.from_models_dir(
            spec.models_dir or "",
            reproject=reproject,
            name=name,
            config=budget,
            k=int(k_text),
            seed=seed,
            **gain,
        )
    except (FileNotFoundError, ValueError) as exc:
        raise DoughUserError(f"policy {name!r}: {exc}") from None
