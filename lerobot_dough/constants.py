"""Shared constants: the one place that defines image sizes, goal width, action ranges and colour thresholds.

Every module (simulator, reward, dataset, policy, augmentation, robots, game) imports from here so that the
simulated and the real cell, the recorded data and the trained policies always agree.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import numpy as np

# --- Images -------------------------------------------------------------------------------------------------
#: Policy / reward image: square, as in the thesis (5.1.1, 5.3).
POLICY_IMAGE_SIZE: int = 128
#: Display image for the game UI, (height, width), 4:3 like the thesis's 960x720 crop of the 1280x720 camera.
DISPLAY_IMAGE_HW: tuple[int, int] = (480, 640)
#: Radius in display pixels of the ring the game draws around the policy's proposal in correction mode
#: (teleoperators/dough_game/static/game.js draws it with this number): the "same place" a player judges by.
PROPOSAL_RING_PX: int = 14
#: The real camera's native resolution, (height, width).
CAMERA_NATIVE_HW: tuple[int, int] = (720, 1280)

# --- Goal -----------------------------------------------------------------------------------------------------
#: Width of the goal relief vector stored in datasets and fed to policies (one value per policy-image column).
GOAL_WIDTH: int = POLICY_IMAGE_SIZE
#: Names of the five goal shapes, in the order a game session plays them (thesis Fig. 4.5).
GOAL_NAMES: tuple[str, ...] = ("block", "dent", "split", "smooth", "snail")
#: The task string used in free-practice mode (no goal).
FREE_MODE_TASK: str = "free"
#: Image row of the table surface as a fraction of the image height (goal shapes stand on it; y down).
TABLE_ROW_FRACTION: float = 0.75
#: Practice episodes (``dataset.practice``): the largest sideways shift of a practice scene (normalised image
#: widths), the largest change of the gripper's start height (normalised image heights), and the distance pieces
#: keep from the image borders. The held-out task variants (``envs.task_variants``) lie beyond the first two.
PRACTICE_MAX_SHIFT: float = 0.08
PRACTICE_MAX_LIFT: float = 0.04
PRACTICE_BORDER: float = 0.03
#: The goal line drawn over display images (the game, ``DoughEnv.render()``): dashes of these RGB colours
#: alternate along it, dashed yellow-magenta as in the thesis (5.1.1).
GOAL_LINE_COLORS: tuple[tuple[int, int, int], ...] = ((255, 0, 255), (255, 255, 0))
#: Dash length and line width of the goal line in pixels of a display image (``DISPLAY_IMAGE_HW``); other image
#: sizes scale them with the image width.
GOAL_LINE_DASH: int = 10
GOAL_LINE_WIDTH: int = 3

# --- Actions <x, y, gamma, d> (thesis 4.1.1 and 5.1.3) -------------------------------------------------------
ACTION_NAMES: tuple[str, ...] = ("x", "y", "gamma", "d")
ACTION_DIM: int = len(ACTION_NAMES)
STATE_NAMES: tuple[str, ...] = ACTION_NAMES
#: Suffix of a robot's position features (``x.pos``, ...): LeRobot's ``lerobot-rollout`` routes only robot floats
#: ending in ``.pos`` / ``.vel`` to the policy and the recorded dataset.
ROBOT_POSITION_SUFFIX: str = ".pos"
#: Gripper orientation codes gamma and their angle about the tool axis in degrees.
GAMMA_VALUES: tuple[int, ...] = (-1, 0, 1)
GAMMA_TO_DEGREES: dict[int, float] = {-1: -90.0, 0: 0.0, 1: 90.0}
#: Absolute actions: x, y are normalised image coordinates (0 = left / top), d = 0 closed .. 1 open.
ABS_ACTION_LOW = np.array([0.0, 0.0, -1.0, 0.0], dtype=np.float32)
ABS_ACTION_HIGH = np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32)
#: Relative actions: translation and opening deltas, orientation as a cyclic step in {-1, 0, 1}.
REL_ACTION_LOW = np.array([-1.0, -1.0, -1.0, -1.0], dtype=np.float32)
REL_ACTION_HIGH = np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32)
#: Index of gamma in an action vector.
GAMMA_INDEX: int = 2

# --- Dough colour segmentation (thesis 4.2.1), OpenCV HSV: H in [0, 180), S and V in [0, 256) -----------------
#: Green dough in front of a blue curtain; tuned on photo-like test scenes (folds, foil glints, shading, JPEG).
DOUGH_HSV_LOW: tuple[int, int, int] = (35, 60, 30)
DOUGH_HSV_HIGH: tuple[int, int, int] = (85, 255, 255)
#: Morphological opening kernel, as a fraction of the image width (3 px at 128 px).
MORPH_KERNEL_FRACTION: float = 3 / 128
#: Connected regions smaller than this fraction of the image area are dropped.
MIN_REGION_AREA_FRACTION: float = 20 / (128 * 128)
#: Keep threshold regions that survive the opening whole, thin parts included (MaskConfig.reconstruct). Off: the
#: thesis's pipeline, which recorded datasets' rewards were computed with (docs/tasks.md, "Thin dough parts").
MASK_RECONSTRUCT: bool = False

# --- Env observation keys (gymnasium, as LeRobot's ``preprocess_observation`` reads them) ---------------------
#: The policy image (HWC uint8), the absolute state and the goal relief of a ``DoughEnv`` observation; LeRobot
#: forwards only these three keys (``envs.episode.Observation`` converts them to and from the dataset keys).
ENV_PIXELS: str = "pixels"
ENV_STATE: str = "agent_pos"
ENV_GOAL: str = "environment_state"

# --- Dataset schema keys (LeRobotDataset v3) -------------------------------------------------------------------
OBS_IMAGE: str = "observation.image"
OBS_STATE: str = "observation.state"
OBS_GOAL: str = "observation.goal"
#: The dough's own relief, measured from the camera image by the reward's mask (a policy input, not a
#: dataset column): the same units as the goal, so a policy can compare the two column by column.
OBS_RELIEF: str = "observation.relief"
ACTION: str = "action"
REWARD: str = "next.reward"
DONE: str = "next.done"
#: The episode ends on this frame by a time limit (a horizon or step limit: the state could still improve), not
#: by a true end; always together with ``next.done`` (gymnasium's terminated/truncated; LeRobot's own name).
TRUNCATED: str = "next.truncated"
#: Default frames per second written into datasets (one transition per "frame").
DATASET_FPS: int = 5
#: Bookkeeping columns of dough datasets (docs/dataset.md documents each one).
OBS_IOU: str = "observation.iou"
TURN: str = "turn"
SESSION: str = "session"
PLAYER_ID: str = "player_id"
SOURCE: str = "source"
AUGMENT_PARAMS: str = "augment.params"
KEYFRAME: str = "keyframe"
CORRECTION: str = "correction"
#: Length of the ``augment.params`` vector (zeros for non-augmented frames).
AUGMENT_PARAMS_DIM: int = 8
#: ``source`` codes: who produced a frame.
SOURCE_CODES: dict[str, int] = {
    "human": 0,
    "scripted": 1,
    "crop": 2,
    "model": 3,
    "policy": 4,
    "correction": 5,
}

# --- Packaged configs -------------------------------------------------------------------------------------------
#: The ready configs and presets (YAML), inside the package so that an installed wheel has them too; a checkout's
#: top-level ``configs/`` is a link to this folder (lerobot_dough/utils/configs.py loads them).
CONFIGS_DIR: Path = Path(str(resources.files("lerobot_dough") / "configs"))
