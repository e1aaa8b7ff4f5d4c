# CellConfig.preset("fast") (--fidelity=fast): a coarser grid and longer substeps (docs/simulator.md).
# A sim file holds the fields of lerobot_dough.sim.config.CellConfig that its fidelity changes.
fidelity: fast
grid_res: 48
particles_per_cell_side: 2
dt: 6.0e-4
