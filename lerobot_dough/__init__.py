"""lerobot-dough: learned robotic dough shaping as LeRobot extensions."""

__version__ = "0.1.0"
