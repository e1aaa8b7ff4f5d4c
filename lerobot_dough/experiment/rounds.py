"""Correction rounds (DAgger, thesis 8.1): the policy proposes, a corrector accepts or corrects, the executed
actions are recorded and joined to D_src as a new dataset.

A simulated round plays practice episodes (``dataset.practice``: the evaluation tasks' start states, shifted)
in the one episode loop: ``Corrected(policy, corrector)`` decides, the cell executes, ``envs.episode.recording``
writes the executed action with its real outcome (IoU(s_{t+1}) of the state it led to) and whether it was a
correction. Two correctors: the scripted player (``sources.player``, one sampled ``PlayerProfile``: it reads
only the image, the goal, the gripper state and the running score, as a player in the game's correction mode)
and the simulator oracle (``planning.oracle``: it peeks at the simulator's state, so its rounds are a ceiling).

A human round is a dataset played with ``lerobot-dough play --policy_path=...`` (correction mode); it joins D_src
through the same :func:`aggregate_round`.

Columns: the recorder writes our ``correction`` column; the joined dataset also carries ``intervention`` (bool,
shape (1,): the name and type LeRobot 0.6.1's DAgger rollout strategy records), a copy of ``correction`` added
with LeRobot's ``dataset_tools.add_features``. :func:`intervention_flags` reads either, so older datasets keep
loading.

Start states: round r's episode p starts from ``practice_start(p, default_rng([seed, ROUND_SESSION + r *
ROUND_STRIDE + p]))``. Collection seeds its practice episodes with sessions ``PRACTICE_SESSION + p`` (1e6 + p)
and its game sessions below 1e6; evaluation does not draw practice starts at all (it resets the tasks' exact
start states with ``seed + 1000 a + i``). Sessions from 2e6 up are therefore no collection's and no evaluation's.
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_dough.constants import (
    ABS_ACTION_HIGH,
    ABS_ACTION_LOW,
    CORRECTION,
    DISPLAY_IMAGE_HW,
    PROPOSAL_RING_PX,
    SOURCE,
    SOURCE_CODES,
)
from lerobot_dough.envs.episode import (
    ActionSource,
    Observation,
    SimulatorView,
    WorldStep,
    recording,
    run_episode,
)
from lerobot_dough.utils.errors import DoughUserError

logger = logging.getLogger(__name__)

#: LeRobot 0.6.1's DAgger column (``lerobot.rollout.context``: bool, shape (1,)).
INTERVENTION: str = "intervention"
INTERVENTION_FEATURE: dict[str, Any] = {"dtype": "bool", "shape": (1,), "names": None}
#: Round episodes are recorded as sessions from here on (see the module docstring).
ROUND_SESSION: int = 2_000_000
#: Sessions per round: round r's episodes are ROUND_SESSION + r * ROUND_STRIDE + p.
ROUND_STRIDE: int = 100_000
CORRECTORS: tuple[str, ...] = ("player", "oracle")
#: ``RoundsSettings.baselines``: the rounds that retrain BC and the control.
BASELINES: tuple[str, ...] = ("every", "last")
#: What a joined dataset says about itself (settings and the round's counts).
ROUND_FILE: str = "meta/dough_round.json"
#: Marks a folder this code is building (only such a folder is ever removed, by a later run).
_BUILDING_MARKER: str = ".dough_round_building"


@dataclass
class RoundsSettings:
    """The experiment's correction rounds (``experiment.round_stage``): ``settings.rounds`` of a preset."""

    #: Correction rounds after the main runs (0 = none); round r's policy proposes round r+1's data.
    k: int = 0
    #: Practice episodes per round and chain (one chain per training seed); the 8 tasks in turn.
    episodes: int = 8
    #: player (the scripted player, from what a player sees) | oracle (the simulator oracle: it peeks).
    corrector: str = "player"
    #: The dataset variant whose IQL policies propose (and whose data the rounds extend).
    variant: str = "src"
    #: Also train the more-data control: as many added transitions of the demonstrator's practice episodes.
    control: bool = True
    #: When BC and the control are retrained: every round, or the last one only (their data is still gathered
    #: every round, so the last round's rows train on all of it; saves two runs per chain and earlier round).
    baselines: str = "every"
    #: Also evaluate the rounds' policies on the held-out variants (the round table reads the practised tasks).
    heldout: bool = True
    #: When the corrector accepts a proposal (:class:`AcceptanceRule`; e.g. ``same_place_px``: a wider ring,
    #: fewer corrections). Defined below, hence the factory.
    acceptance: AcceptanceRule = field(default_factory=lambda: AcceptanceRule())

    def __post_init__(self) -> None:
        if self.k < 0 or self.episodes < 1:
            raise ValueError(
                f"rounds: k must be >= 0 and episodes >= 1, got k={self.k}, episodes={self.episodes}"
            )
        if self.corrector not in CORRECTORS:
            raise ValueError(f"rounds.corrector must be one of {list(CORRECTORS)}, got {self.corrector!r}")
        if self.baselines not in BASELINES:
            raise ValueError(f"rounds.baselines must be one of {list(BASELINES)}, got {self.baselines!r}")

    def baselines_in(self, round_index: int) -> bool:
        """Whether round ``round_index`` (1..k) retrains BC and the control."""
        return self.baselines == "every" or round_index == self.k


# --- the world and the correctors --------------------------------------------------------------------------------


class PracticeWorld:
    """A simulated cell started from a practice start (``dataset.practice.PracticeStart``), as a world of the
    episode loop: observations with their IoU and the simulator (for the oracle), no evaluation task."""

    def __init__(self, fidelity: str = "default") -> None:
        from lerobot_dough.envs.sim_cell import SimulatedCell
        from lerobot_dough.sim import CellConfig, DoughCell

        self.sim = SimulatedCell(DoughCell(CellConfig.preset(fidelity).validate()))  # type: ignore[arg-type]
        self._steps = 0

    def reset(self, start: Any, seed: int) -> Observation:
        self.sim.set_goal(start.goal())
        self._steps = 0
        return self._observation(self.sim.reset(start.layout, start.gripper, seed=seed))

    def step(self, action: np.ndarray) -> WorldStep:
        seen = self.sim.step(np.asarray(action, dtype=np.float64))
        self._steps += 1
        assert seen.report is not None
        return WorldStep(self._observation(seen), np.asarray(seen.report.executed, dtype=np.float64))

    def _observation(self, seen: Any) -> Observation:
        cell = self.sim.cell
        return Observation(
            image=seen.image,
            state=np.clip(seen.state, ABS_ACTION_LOW, ABS_ACTION_HIGH).astype(np.float32),
            goal=self.sim.goal,
            iou=float(seen.iou),
            step=self._steps,
            simulator=SimulatorView(cell.cfg, cell.snapshot),
        )


@dataclass(frozen=True)
class AcceptanceRule:
    """When a corrector accepts a proposal (docs/rounds.md, "When a proposal is accepted", has the numbers).

    The player judges what the game shows it: the proposal's ring on the camera image, its orientation and its
    opening. It accepts when the proposal has its own action's orientation and grip phase (closing, holding or
    opening the fingers) and puts each fingertip, and the height, within ``same_place_px`` display pixels of
    where its own action would (the ring the game draws around a proposal has this radius).

    The oracle peeks, so it judges the outcome by its own objective: the proposal followed by the rest of its
    plan must score within ``oracle_epsilon`` (IoU) of its plan.
    """

    #: "The same place" on the game's display (``DISPLAY_IMAGE_HW``), in display pixels.
    same_place_px: float = float(PROPOSAL_RING_PX)
    #: The oracle accepts a proposal whose planned outcome scores at most this much (IoU) below its own plan's.
    oracle_epsilon: float = 0.01

    def __post_init__(self) -> None:
        if not self.same_place_px > 0 or not self.oracle_epsilon >= 0:
            raise ValueError(
                f"acceptance: same_place_px must be > 0 and oracle_epsilon >= 0, got {self.same_place_px} "
                f"and {self.oracle_epsilon}"
            )

    @property
    def radius_x(self) -> float:
        """``same_place_px`` in normalised image widths."""
        return self.same_place_px / DISPLAY_IMAGE_HW[1]

    @property
    def radius_y(self) -> float:
        """``same_place_px`` in normalised image heights."""
        return self.same_place_px / DISPLAY_IMAGE_HW[0]


def _finger_travel(d_change: float) -> float:
    """How far each fingertip moves sideways in the image (normalised widths) when the opening changes by
    ``d_change``: the two finger groups move apart symmetrically."""
    from lerobot_dough.dataset.demonstrator import OPENING_WIDTH

    return float(d_change) * OPENING_WIDTH / 2.0


def grip_phase(d: float, current_d: float, rule: AcceptanceRule) -> int:
    """-1 closing, 0 holding, +1 opening: the fingertips move by more than the rule's radius (or not)."""
    travel = _finger_travel(float(d) - float(current_d))
    return 1 if travel > rule.radius_x else -1 if travel < -rule.radius_x else 0


def agrees(own: np.ndarray, proposal: np.ndarray, current: np.ndarray, rule: AcceptanceRule) -> bool:
    """Whether a player sees ``proposal`` as its own action ``own`` from the gripper state ``current``: the same
    orientation, the same grip phase, each fingertip within ``rule.radius_x`` of its own (x and the opening
    together) and the height within ``rule.radius_y``."""
    own, proposal = np.asarray(own, dtype=np.float64), np.asarray(proposal, dtype=np.float64)
    current = np.asarray(current, dtype=np.float64)
    if round(own[2]) != round(proposal[2]):
        return False
    if grip_phase(own[3], current[3], rule) != grip_phase(proposal[3], current[3], rule):
        return False
    fingertip = abs(proposal[0] - own[0]) + abs(_finger_travel(proposal[3] - own[3]))
    return bool(fingertip <= rule.radius_x + 1e-9 and abs(proposal[1] - own[1]) <= rule.radius_y + 1e-9)


class PlayerCorrector:
    """The scripted player in correction mode: it computes its own action from what it sees and accepts the
    proposal when it looks like the same action on the game's display (:class:`AcceptanceRule`, :func:`agrees`).
    """

    peeks = False

    def __init__(
        self, rng: np.random.Generator, max_steps: int | None = None, rule: AcceptanceRule | None = None
    ) -> None:
        from lerobot_dough.sources.player import ScriptedPlayer

        self.player = ScriptedPlayer(rng, max_steps, name="player")
        self.rule = rule or AcceptanceRule()
        #: The player's own action at the last decision (what a correction executes).
        self.last_own: np.ndarray | None = None

    def reset(self) -> None:
        self.player.reset()

    def correct(self, observation: Observation, proposal: np.ndarray) -> np.ndarray | None:
        from lerobot_dough.sources.correction import shown_proposal

        own = shown_proposal(self.player.act(observation), name="action of the scripted player")
        self.last_own = own
        return None if agrees(own, proposal, observation.state, self.rule) else own

    def close(self) -> None:
        self.player.close()


class OracleCorrector:
    """The simulator oracle as corrector. It PEEKS (plans on the simulator's exact state), so a round with it
    is a ceiling of what corrections can give, not a player's round. It judges by outcome: it accepts a
    proposal when the proposal followed by the rest of its own plan scores (its planning objective) within
    ``rule.oracle_epsilon`` of its plan."""

    peeks = True

    def __init__(self, options: str = "oracle", rule: AcceptanceRule | None = None) -> None:
        from lerobot_dough.planning.spec import make_planner

        self.oracle: Any = make_planner("oracle", options)
        self.rule = rule or AcceptanceRule()
        self.last_own: np.ndarray | None = None

    def reset(self) -> None:
        self.oracle.reset()

    def correct(self, observation: Observation, proposal: np.ndarray) -> np.ndarray | None:
        from lerobot_dough.sources.correction import shown_proposal

        self.oracle.reset()  # a fresh plan for every state: the last decision may have been the proposal
        own = shown_proposal(self.oracle.act(observation), name="action of the oracle")
        self.last_own = own
        plan, best = self.oracle.last_plan, self.oracle.last_score
        if np.array_equal(own, proposal):
            return None
        sequence = np.concatenate([np.asarray(proposal, np.float64)[None], np.asarray(plan, np.float64)[1:]])
        return None if self.oracle.score(observation, sequence) >= best - self.rule.oracle_epsilon else own

    def close(self) -> None:
        self.oracle.close()


def make_corrector(
    name: str,
    rng: np.random.Generator,
    max_steps: int | None = None,
    oracle: str = "oracle",
    rule: AcceptanceRule | None = None,
):
    if name == "player":
        return PlayerCorrector(rng, max_steps, rule)
    if name == "oracle":
        return OracleCorrector(oracle, rule)
    raise DoughUserError(f"--corrector must be one of {list(CORRECTORS)}, got {name!r}")


# --- one simulated round -----------------------------------------------------------------------------------------


@dataclass
class RoundStats:
    """What a round did: its episodes, the proposals the corrector saw and how many it corrected."""

    episodes: int = 0
    proposals: int = 0
    corrections: int = 0
    #: Frames the round adds (transitions + one terminal frame per episode).
    frames: int = 0
    corrector: str = ""
    peeks: bool = False
    per_task: dict[str, list[int]] = field(default_factory=dict)  # task -> [proposals, corrections]
    #: The acceptance rule's settings (:class:`AcceptanceRule`; empty for a human round).
    acceptance: dict[str, float] = field(default_factory=dict)

    @property
    def share(self) -> float:
        """The corrections' share of the proposals."""
        return self.corrections / self.proposals if self.proposals else 0.0

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "share": self.share}


def round_rng(seed: int, round_index: int, episode: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), ROUND_SESSION + int(round_index) * ROUND_STRIDE + int(episode)])


def play_round(
    proposer: ActionSource,
    corrector_name: str,
    recorder: Any,
    *,
    episodes: int,
    seed: int,
    round_index: int = 1,
    fidelity: str = "default",
    on_episode: Any = None,
    rule: AcceptanceRule | None = None,
) -> RoundStats:
    """Play ``episodes`` practice episodes with ``proposer`` proposing and the corrector deciding, into
    ``recorder`` (a ``DoughRecorder``); each episode has its own corrector (the player: one sampled profile),
    accepting by ``rule`` (default :class:`AcceptanceRule`)."""
    from lerobot_dough.dataset.practice import practice_start
    from lerobot_dough.sources.correction import Corrected

    if episodes < 1:
        raise DoughUserError(f"--episodes must be >= 1, got {episodes}")
    world = PracticeWorld(fidelity)
    rule = rule or AcceptanceRule()
    stats = RoundStats(corrector=corrector_name, acceptance=asdict(rule))
    for p in range(episodes):
        rng = round_rng(seed, round_index, p)
        start = practice_start(p, rng)
        horizon = start.task.horizon
        first = world.reset(start, seed=int(rng.integers(2**31)))
        corrector = make_corrector(corrector_name, rng, horizon, rule=rule)
        stats.peeks = bool(corrector.peeks)
        session = ROUND_SESSION + round_index * ROUND_STRIDE + p
        recorder.start_episode(
            start.task.goal_name,
            first.goal,
            "correction",
            player_id=f"{corrector_name}-r{round_index}-{p:03d}",
            session=session,
            initial_iou=first.iou,
            meta={
                "round": round_index,
                "corrector": corrector_name,
                "corrector_peeks": bool(corrector.peeks),
                "practice": start.task.task_id,
                "shift": start.shift,
                "goal_x_offset": start.goal_offset,
            },
        )
        source = Corrected(proposer, corrector, name=f"{proposer.name}+{corrector_name}")
        episode = run_episode(world, source, first, max_steps=horizon, on_step=recording(recorder))
        recorder.end_episode(episode.last.image, episode.last.state, episode.last.iou)
        corrected = int(sum(episode.interventions))
        stats.episodes += 1
        stats.proposals += episode.steps
        stats.corrections += corrected
        stats.frames += episode.steps + 1
        row = stats.per_task.setdefault(start.task.task_id, [0, 0])
        row[0] += episode.steps
        row[1] += corrected
        if on_episode is not None:
            on_episode()
    return stats


# --- columns and aggregation -------------------------------------------------------------------------------------


def intervention_flags(table: Any) -> np.ndarray:
    """Per-frame correction flags of a dataset's frames (an ``hf_dataset`` or a dict of columns):
    ``intervention`` where present, else our ``correction`` (older datasets), else all False."""
    names = getattr(table, "column_names", None) or list(table.keys())
    for key in (INTERVENTION, CORRECTION):
        if key in names:
            return np.asarray(table[key], dtype=bool).reshape(-1)
    return np.zeros(len(table), dtype=bool)


def _has(root: Path, key: str) -> bool:
    info = json.loads((root / "meta" / "info.json").read_text())
    return key in info["features"]


def with_intervention(repo_id: str, root: Path, out: Path) -> Path:
    """``root`` if it has the ``intervention`` column, else a new dataset at ``out``: ``root`` plus
    ``intervention`` = its ``correction`` column (LeRobot's ``add_features``)."""
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.dataset_tools import add_features

    if _has(root, INTERVENTION):
        return root
    ds = LeRobotDataset(repo_id, root=root)
    if CORRECTION in ds.meta.features:
        values = np.asarray(ds.hf_dataset.with_format("numpy")[CORRECTION], dtype=bool).reshape(-1, 1)
    else:
        values = np.zeros((ds.meta.total_frames, 1), dtype=bool)
    add_features(ds, {INTERVENTION: (values, dict(INTERVENTION_FEATURE))}, output_dir=out, repo_id=repo_id)
    for side in ("meta/dough_episodes.jsonl", "meta/dough_splits.json"):
        if (root / side).exists():
            shutil.copy2(root / side, out / side)
    return out


def _check_new(out_root: Path) -> None:
    if out_root.exists() and (not out_root.is_dir() or any(out_root.iterdir())):
        raise DoughUserError(
            f"{out_root} already exists: a round writes a NEW dataset and never replaces one; choose another "
            "--output_root (or remove that folder yourself)"
        )


def _building_dir(out_root: Path) -> Path:
    building = out_root.parent / f".{out_root.name}.building"
    if building.exists():
        if not (building / _BUILDING_MARKER).exists():
            raise DoughUserError(f"{building} exists and was not made by a round: remove or rename it")
        shutil.rmtree(building)  # an interrupted round of ours: rebuilt from its sources
    building.mkdir(parents=True)
    (building / _BUILDING_MARKER).write_text("")
    return building


def aggregate_round(
    source: tuple[str, Path],
    rounds: list[tuple[str, Path]],
    output: tuple[str, Path],
    building: Path,
    info: dict[str, Any] | None = None,
) -> Path:
    """D_src and the round datasets joined into the new dataset ``output`` (repo id, root), with the
    ``intervention`` column; D_src's train/test split is kept (its test episodes stay held out, the round's
    episodes are training episodes). ``building`` is a scratch folder next to the output."""
    from lerobot_dough.dataset.aggregate import aggregate_dough_datasets
    from lerobot_dough.dataset.recorder import EPISODES_SIDECAR
    from lerobot_dough.dataset.splits import SPLITS_FILE
    from lerobot_dough.utils.files import write_json_atomic

    out_repo, out_root = output[0], Path(output[1])
    _check_new(out_root)
    parts = [source, *rounds]
    for _, root in parts:
        if not (Path(root) / "meta" / "info.json").exists():
            raise DoughUserError(f"{root} holds no LeRobot dataset (no meta/info.json)")
    ready = [
        with_intervention(repo, Path(root), building / f"part{k}") for k, (repo, root) in enumerate(parts)
    ]
    joined = building / "joined"
    aggregate_dough_datasets([r for r, _ in parts], out_repo, ready, joined, concatenate=False)
    lines, offset, counts = [], 0, []
    for root in ready:
        n = int(json.loads((root / "meta" / "info.json").read_text())["total_episodes"])
        path = root / EPISODES_SIDECAR
        if path.exists():
            for line in path.read_text().splitlines():
                if line.strip():
                    record = json.loads(line)
                    record["episode_index"] += offset
                    lines.append(json.dumps(record))
        counts.append(n)
        offset += n
    if lines and len(lines) == offset:
        (joined / EPISODES_SIDECAR).write_text("\n".join(lines) + "\n")
    src_splits = ready[0] / SPLITS_FILE
    if src_splits.exists():
        splits = json.loads(src_splits.read_text())
        added = list(range(counts[0], offset))
        splits["train"] = sorted([*splits["train"], *added])
        splits["rounds_added"] = added
        (joined / SPLITS_FILE).write_text(json.dumps(splits, indent=2))
    write_json_atomic(
        joined / ROUND_FILE,
        {**(info or {}), "source_episodes": counts[0], "added_episodes": offset - counts[0]},
    )
    out_root.parent.mkdir(parents=True, exist_ok=True)
    if out_root.exists():
        out_root.rmdir()  # the empty folder _check_new allowed
    joined.rename(out_root)
    return out_root


def dataset_stats(repo_id: str, root: Path, episodes: list[int] | None = None) -> RoundStats:
    """A recorded correction dataset's counts (a human round): proposals = transitions of its correction
    episodes, corrections = their flagged frames."""
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(repo_id, root=root)
    table = ds.hf_dataset.with_format("numpy")
    source = np.asarray(table[SOURCE]).reshape(-1)
    done = np.asarray(table["next.done"]).reshape(-1).astype(bool)
    flags = intervention_flags(table)
    mine = (source == SOURCE_CODES["correction"]) & ~done
    return RoundStats(
        episodes=int(ds.meta.total_episodes),
        proposals=int(mine.sum()),
        corrections=int((flags & mine).sum()),
        frames=int(ds.meta.total_frames),
        corrector="human",
    )


# --- the command -------------------------------------------------------------------------------------------------


@dataclass
class CorrectConfig:
    """``lerobot-dough correct``: one correction round joined to D_src as a new dataset (docs/rounds.md).

    Simulated: ``--policy_path`` proposes, ``--corrector`` decides, ``--episodes`` practice episodes. Human:
    ``--from_root`` names a dataset played with ``lerobot-dough play --policy_path=...`` (no simulation).
    """

    #: Repo id of D_src, the dataset the round joins (never changed; default local/<folder name>).
    source_repo_id: str = ""
    #: Local folder of D_src.
    source_root: str = ""
    #: Repo id of the new dataset (default local/<folder name>).
    output_repo_id: str = ""
    #: Local folder of the new dataset: D_src plus the round (must not exist).
    output_root: str = ""
    #: The policy that proposes (a LeRobot ``pretrained_model`` folder); simulated rounds only.
    policy_path: str = ""
    #: player (the scripted player, sees what a player sees) | oracle (the simulator oracle: it peeks).
    corrector: str = "player"
    #: Practice episodes of the round.
    episodes: int = 8
    #: Seed of the round's start states and player profiles.
    seed: int = 0
    #: Which round this is (1, 2, ...): part of the start-state seeds, so rounds do not repeat starts.
    round_index: int = 1
    #: Simulator fidelity preset of a simulated round: fast | default | high (docs/simulator.md).
    fidelity: str = "default"
    #: When the corrector accepts a proposal (``--acceptance.same_place_px``, ``--acceptance.oracle_epsilon``).
    acceptance: AcceptanceRule = field(default_factory=AcceptanceRule)
    #: Repo id of a human round's dataset (default local/<folder name>).
    from_repo_id: str = ""
    #: A human round: the correction dataset played with `lerobot-dough play --policy_path=...` (no simulation).
    from_root: str = ""

    def validate(self) -> None:
        for key in ("source_root", "output_root"):
            if not getattr(self, key):
                raise DoughUserError(f"--{key} is required")
        human = bool(self.from_root)
        if human == bool(self.policy_path):
            raise DoughUserError(
                "give either --policy_path (a simulated round) or --from_root (a human round played with "
                "`lerobot-dough play --policy_path=...`)"
            )
        if self.corrector not in CORRECTORS:
            raise DoughUserError(f"--corrector must be one of {list(CORRECTORS)}, got {self.corrector!r}")
        if self.episodes < 1:
            raise DoughUserError(f"--episodes must be >= 1, got {self.episodes}")
        if not Path(self.source_root, "meta", "info.json").exists():
            raise DoughUserError(f"--source_root {self.source_root} holds no LeRobot dataset")
        if Path(self.output_root).resolve() == Path(self.source_root).resolve():
            raise DoughUserError("--output_root must differ from --source_root: a round never edits D_src")


def _repo(repo_id: str, root: str) -> str:
    return repo_id or f"local/{Path(root).name}"


def run_round(cfg: CorrectConfig, proposer: ActionSource | None = None) -> dict[str, Any]:
    """One round as :class:`CorrectConfig` says; returns the summary (also in the new dataset's
    ``meta/dough_round.json``). ``proposer`` overrides ``--policy_path`` (tests, the pipeline)."""
    from lerobot_dough.dataset.recorder import DoughRecorder

    cfg.validate()
    out_root = Path(cfg.output_root)
    _check_new(out_root)
    source = (_repo(cfg.source_repo_id, cfg.source_root), Path(cfg.source_root))
    output = (_repo(cfg.output_repo_id, cfg.output_root), out_root)
    building = _building_dir(out_root)
    try:
        if cfg.from_root:
            human = (_repo(cfg.from_repo_id, cfg.from_root), Path(cfg.from_root))
            stats = dataset_stats(*human)
            rounds = [human]
        else:
            from tqdm import tqdm

            if proposer is None:
                from lerobot_dough.sources.checkpoint import Checkpoint

                proposer = Checkpoint(cfg.policy_path, name="policy")
            round_root = building / "round"
            with (
                DoughRecorder.create(f"{output[0]}_round", round_root) as rec,
                tqdm(total=cfg.episodes, desc=f"round {cfg.round_index} ({cfg.corrector})") as bar,
            ):
                stats = play_round(
                    proposer,
                    cfg.corrector,
                    rec,
                    episodes=cfg.episodes,
                    seed=cfg.seed,
                    round_index=cfg.round_index,
                    fidelity=cfg.fidelity,
                    on_episode=bar.update,
                    rule=cfg.acceptance,
                )
            rounds = [(f"{output[0]}_round", round_root)]
        summary = {
            "round": cfg.round_index,
            "policy_path": cfg.policy_path,
            "from_root": cfg.from_root,
            "seed": cfg.seed,
            **stats.as_dict(),
        }
        aggregate_round(source, rounds, output, building, info=summary)
    finally:
        if building.exists():
            shutil.rmtree(building)
    print(
        f"round {cfg.round_index}: {stats.episodes} episodes, {stats.proposals} proposals, "
        f"{stats.corrections} corrected ({100 * stats.share:.1f} %), corrector {stats.corrector}"
        f"{' (peeks)' if stats.peeks else ''}; new dataset {out_root}"
    )
    return summary
