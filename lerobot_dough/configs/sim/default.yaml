# CellConfig.preset("default") (--fidelity=default): CellConfig's own defaults. A sim file holds the fields of
# lerobot_dough.sim.config.CellConfig that its fidelity changes.
fidelity: default
