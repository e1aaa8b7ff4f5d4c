"""The simulated dough cell: 2-D side-view MLS-MPM elastoplastic dough in NVIDIA Warp, a kinematic Robotiq
gripper seen from the side, straight-line motion with settling, and a camera rendering.

Public API (see ``docs/simulator.md``)::

    from lerobot_dough.sim import CellConfig, DoughCell, DoughLayout, DoughPiece

    cell = DoughCell(CellConfig(), seed=0)
    cell.reset(DoughLayout.default())
    report = cell.step(np.array([0.5, 0.6, 0, 0.0]))  # absolute <x, y, gamma, d>
    image = cell.render()  # (128, 128, 3) uint8
"""

from lerobot_dough.sim.cell import BatchedDoughCell, CellState, DoughCell, MotionReport
from lerobot_dough.sim.config import CellConfig
from lerobot_dough.sim.geometry import image_to_world, world_to_image
from lerobot_dough.sim.layout import DoughLayout, DoughPiece

__all__ = [
    "BatchedDoughCell",
    "CellConfig",
    "CellState",
    "DoughCell",
    "DoughLayout",
    "DoughPiece",
    "MotionReport",
    "image_to_world",
    "world_to_image",
]
