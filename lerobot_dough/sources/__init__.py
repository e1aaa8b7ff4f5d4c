"""Action sources: everything that acts in the one episode loop (``lerobot_dough.envs.episode``).

Each implements ``ActionSource`` (``reset()``, ``act(observation) -> absolute action``, ``close()``):
``random`` (uniform actions, pi_random), ``player`` (the scripted player), ``checkpoint`` (a LeRobot policy through
``PolicyRunner``), ``teleop`` (a LeRobot teleoperator), ``correction`` (a proposal and its corrector); the
planners (``planning.oracle``, ``planning.world_model_mpc``) and the reference scripts
(``envs.episode.ReferenceScript``) are sources too. ``factory`` builds one from a ``NAME=PATH`` entry.
"""
