# CellConfig.preset("high") (--fidelity=high): a finer grid, more particles and shorter substeps
# (docs/simulator.md).
# A sim file holds the fields of lerobot_dough.sim.config.CellConfig that its fidelity changes.
fidelity: high
grid_res: 96
particles_per_cell_side: 3
dt: 2.5e-4
