"""The Warp substep against the independent NumPy reference: same inputs, close outputs."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_dough.sim import CellConfig, DoughCell
from lerobot_dough.sim.geometry import ToolPose, pack_tool_frames, plan_motion
from lerobot_dough.sim.reference import RefParams, plasticity, substep


def _one_substep_both(cell: DoughCell, frame: np.ndarray, settling: bool) -> tuple[dict, dict]:
    b = cell._batch
    n = int(b._n_particles[0])
    before = {k: getattr(b, k).numpy()[0].copy() for k in ("x", "v", "C", "F", "mass")}
    grip_prev = tuple(bool(g) for g in b.grip_cur.numpy()[0])
    tools = np.zeros((1, b._tools_capacity, frame.size), dtype=np.float32)
    tools[0, 0] = frame
    b.tools.assign(tools)
    b.n_frames.assign(np.array([0 if settling else 1], dtype=np.int32))
    b.contact.zero_()
    b._launch_substep(0)
    warp_out = {k: getattr(b, k).numpy()[0][:n] for k in ("x", "v", "C", "F")}
    warp_out["grid_v"] = b.grid_v.numpy()[0]
    warp_out["contact"] = bool(b.contact.numpy()[0])
    warp_out["grip"] = tuple(bool(g) for g in b.grip_cur.numpy()[0])
    ref = substep(RefParams.from_warp(b.params), before["x"][:n], before["v"][:n], before["C"][:n],
                  before["F"][:n], before["mass"][:n], (b.nx, b.nz), frame, settling, grip_prev)  # fmt: skip
    return warp_out, ref


@pytest.mark.parametrize("scenario", ["dent", "grip"])
def test_warp_substep_matches_numpy_reference(scenario: str) -> None:
    cell = DoughCell(CellConfig(), seed=3)
    cell.reset()
    if scenario == "dent":  # closed tool pressing into the dough, still moving down
        cell.step(np.array([0.5, 0.55, 0, 0.0]))
        cell.step(np.array([0.5, 0.64, 0, 0.0]))
        target = np.array([0.5, 0.70, 0, 0.0])
    else:  # fingers closed on the dough and lifting: exercises the sticky grip
        cell.step(np.array([0.5, 0.745, 0, 1.0]))
        cell.step(np.array([0.5, 0.745, 0, 0.6]))
        target = np.array([0.5, 0.6, 0, 0.6])
    b = cell._batch
    start = ToolPose(*b._pose[0])
    poses = plan_motion(cell.cfg, start, ToolPose.from_action(cell.cfg, target))
    frame = pack_tool_frames(cell.cfg, start, poses)[0]
    for settling in (False, True):
        warp_out, ref = _one_substep_both(cell, frame, settling)
        assert warp_out["contact"] and bool(ref["contact"])
        assert warp_out["grip"] == tuple(bool(g) for g in ref["grip"])
        if scenario == "grip":
            assert all(warp_out["grip"])
        np.testing.assert_allclose(warp_out["grid_v"], ref["grid_v"], atol=2e-4, rtol=1e-3)
        np.testing.assert_allclose(warp_out["v"], ref["v"], atol=2e-4, rtol=1e-3)
        np.testing.assert_allclose(warp_out["x"], ref["x"], atol=1e-6)
        np.testing.assert_allclose(warp_out["F"], ref["F"], atol=2e-5)
        np.testing.assert_allclose(warp_out["C"], ref["C"], atol=0.05, rtol=1e-3)
        # the state really changed in this substep (the comparison is not of two copies of the input)
        assert np.abs(ref["v"]).max() > 1e-3


def test_plasticity_preserves_volume_and_projects_onto_yield_surface() -> None:
    rng = np.random.default_rng(0)
    f = np.eye(2) + 0.3 * rng.normal(size=(200, 2, 2))
    f = f[np.linalg.det(f) > 0.2]
    out = plasticity(f, yield_strain=0.05)
    np.testing.assert_allclose(np.linalg.det(out), np.linalg.det(f), rtol=1e-9)
    s = np.linalg.svd(out, compute_uv=False)
    eps = np.log(s)
    dev = np.linalg.norm(eps - eps.mean(axis=1, keepdims=True), axis=1)
    assert dev.max() <= 0.05 + 1e-9
    small = np.eye(2)[None] * 1.01
    np.testing.assert_allclose(plasticity(small, 0.05), small)


def test_parallel_kernels_match_the_serial_cpu_path() -> None:
    """The CUDA path (one launch per kernel and substep over the full grid) and the CPU path (a whole step in one
    launch on the active grid region) run the same per-particle / per-node code: same state after a dent."""
    cells = []
    for parallel in (False, True):
        cell = DoughCell(CellConfig(), seed=5)
        cell._batch._serial = not parallel  # the parallel kernels run on CPU too
        cell.reset()
        reports = [cell.step(np.array(a)) for a in ([0.5, 0.55, 0, 0.0], [0.5, 0.66, 0, 0.0])]
        assert reports[1].contact and reports[1].substeps > 0
        cells.append(cell)
    serial, parallel = cells
    np.testing.assert_allclose(serial.particles(), parallel.particles(), atol=1e-5)
    np.testing.assert_allclose(serial.deformation(), parallel.deformation(), atol=1e-4)
