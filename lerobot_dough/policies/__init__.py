"""Policies for dough shaping (LeRobot plug-ins)."""
