"""The simulator's CUDA path against its CPU path on small cases.

On CUDA a substep is three parallel kernels (``p2g``, ``grid_update``, ``g2p``; one thread per particle / node,
recorded once and replayed) and the settling checks read one float per env from the device; on CPU a whole step
is one serial launch (``simulate_step``). Each test puts a CUDA cell in exactly a CPU cell's state
(``snapshot`` / ``restore``) and compares what both do next.

Needs warp-lang (the kernels) and OpenCV (the renderer), else the module skips, and a CUDA device Warp can see,
else each test skips.
"""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.gpu

wp = pytest.importorskip("warp", reason="the simulator's kernels are NVIDIA Warp kernels (warp-lang)")
pytest.importorskip("cv2", reason="the simulator's renderer needs OpenCV")

from lerobot_dough.sim import BatchedDoughCell, CellConfig, DoughCell, DoughLayout  # noqa: E402
from lerobot_dough.sim.geometry import ToolPose, pack_tool_frames, plan_motion  # noqa: E402


@pytest.fixture(autouse=True)
def _warp_cuda() -> None:
    # a fixture, not a module-level skip: the default run deselects these tests without initialising Warp
    if not wp.is_cuda_available():
        pytest.skip("Warp sees no CUDA device")


#: Closed tool pressing into the dough, then still moving down (as tests/sim/test_reference.py).
DENT = ([0.5, 0.55, 0, 0.0], [0.5, 0.64, 0, 0.0])
#: Fingers closed on the dough: the next lift exercises the sticky grip (grip flags of the last substep).
GRIP = ([0.5, 0.745, 0, 1.0], [0.5, 0.745, 0, 0.6])


def _cpu_cell(seed: int, actions) -> DoughCell:
    cell = DoughCell(CellConfig(), seed=seed)
    cell.reset()
    for a in actions:
        cell.step(np.array(a))
    return cell


def _sync(cell: DoughCell, state, grip: np.ndarray) -> None:
    """Put ``cell`` in ``state``, with the grip flags of the last substep (not part of a snapshot)."""
    cell.restore(state)
    cell._batch.grip_cur.assign(grip)


def _cuda_twin(cell: DoughCell) -> DoughCell:
    twin = DoughCell(CellConfig(device="cuda"), seed=0)
    _sync(twin, cell.snapshot(), cell._batch.grip_cur.numpy())
    assert twin._batch.device.is_cuda and not twin._batch._serial  # the parallel kernels
    return twin


def _one_substep(cell: DoughCell, frame: np.ndarray, settling: bool) -> dict:
    """One substep with the tool at ``frame`` (moving, or at rest when ``settling``) on the cell's device path."""
    b = cell._batch
    n = int(b._n_particles[0])
    tools = np.zeros((1, b._tools_capacity, frame.size), dtype=np.float32)
    tools[0, 0] = frame
    b.tools.assign(tools)
    b.n_frames.assign(np.array([0 if settling else 1], dtype=np.int32))
    b.contact.zero_()
    b.max_speed.zero_()
    b._launch_substep(0)
    out = {k: getattr(b, k).numpy()[0][:n].astype(np.float64) for k in ("x", "v", "C", "F")}
    out["grid_v"] = b.grid_v.numpy()[0].astype(np.float64)
    out["contact"] = bool(b.contact.numpy()[0])
    out["grip"] = tuple(bool(g) for g in b.grip_cur.numpy()[0])
    out["speed"] = float(b.max_speed.numpy()[0])
    return out


@pytest.mark.parametrize("scenario", ["dent", "grip"])
def test_cuda_substep_matches_the_cpu_substep(scenario: str) -> None:
    """p2g / grid_update / g2p on CUDA against the serial CPU substep, from the same state and tool frame."""
    cpu = _cpu_cell(3, DENT if scenario == "dent" else GRIP)
    target = np.array([0.5, 0.70, 0, 0.0] if scenario == "dent" else [0.5, 0.6, 0, 0.6])
    start = ToolPose(*cpu._batch._pose[0])
    frame = pack_tool_frames(
        cpu.cfg, start, plan_motion(cpu.cfg, start, ToolPose.from_action(cpu.cfg, target))
    )[0]
    state, grip = cpu.snapshot(), cpu._batch.grip_cur.numpy().copy()
    gpu = _cuda_twin(cpu)
    for settling in (False, True):
        _sync(cpu, state, grip)
        _sync(gpu, state, grip)
        ref, out = _one_substep(cpu, frame, settling), _one_substep(gpu, frame, settling)
        # discrete outcomes: the same fingertip contact and grip flags
        assert out["contact"] == ref["contact"] and ref["contact"]
        assert out["grip"] == ref["grip"]
        if scenario == "grip":
            assert all(out["grip"])
        # Both are float32; CUDA sums the scatter with atomics in another order and contracts multiply-adds
        # differently, so values differ by float rounding amplified at nearly empty grid nodes (mv / m). These
        # are the tolerances tests/sim/test_reference.py allows against float64 NumPy, so they bound the
        # difference of two float32 paths too, while any wrong kernel term moves values by far more.
        np.testing.assert_allclose(out["grid_v"], ref["grid_v"], atol=2e-4, rtol=1e-3)
        np.testing.assert_allclose(out["v"], ref["v"], atol=2e-4, rtol=1e-3)
        np.testing.assert_allclose(out["x"], ref["x"], atol=1e-6)
        np.testing.assert_allclose(out["F"], ref["F"], atol=2e-5)
        np.testing.assert_allclose(out["C"], ref["C"], atol=0.05, rtol=1e-3)
        assert out["speed"] == pytest.approx(ref["speed"], rel=1e-3, abs=1e-4)
        assert np.abs(ref["v"]).max() > 1e-3  # the substep did something


def _mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_cuda_steps_match_cpu_steps() -> None:
    """Whole steps (simulated motion near the dough, kinematic motion away from it, settling with its
    host-side convergence checks) on CUDA against the CPU from the same state."""
    cpu = _cpu_cell(5, DENT[:1])
    gpu = _cuda_twin(cpu)
    every = cpu.cfg.settle_check_every
    contacts = []
    for action in ([0.5, 0.66, 0, 0.0], [0.35, 0.7, 1, 0.5], [0.5, 0.3, 0, 1.0]):  # dent, wide push, lift off
        ref, out = cpu.step(np.array(action)), gpu.step(np.array(action))
        assert out.contact == ref.contact and out.clamped == ref.clamped
        assert out.motion_substeps == ref.motion_substeps  # planned on the host: identical
        # a settling check whose speed lies within rounding of settle_speed may end one block earlier or later
        assert abs(out.substeps - ref.substeps) <= 3 * every
        contacts.append(ref.contact)
    assert contacts[0] and contacts[1]  # the dough was really worked
    x_cpu, x_gpu = cpu.particles(), gpu.particles()
    diff = np.linalg.norm(x_gpu - x_cpu, axis=1)
    # Thousands of substeps let rounding differences grow through contact and plasticity: at most 2 mm (0.4 dx,
    # the bound tests/sim/test_cell.py allows a batched CPU cell against single cells), 0.2 mm on average.
    assert diff.max() < 2e-3 and diff.mean() < 2e-4, (diff.max(), diff.mean())
    assert abs(gpu.dough_area() - cpu.dough_area()) / cpu.dough_area() < 0.01
    assert _mask_iou(gpu.dough_mask_truth(), cpu.dough_mask_truth()) > 0.97


def test_batched_cuda_cell_matches_single_cpu_cells() -> None:
    """A batch of three on CUDA (different layouts and particle counts, a dent, a far kinematic move, and a
    twin of the first env) against single CPU cells in the same states."""
    layouts = [DoughLayout.default(), DoughLayout.rectangle(0.4, 0.2, 0.12), DoughLayout.default()]
    seeds = (3, 4, 3)
    actions = np.array([[0.5, 0.62, 0, 0.0], [0.2, 0.3, 1, 1.0], [0.5, 0.62, 0, 0.0]])
    singles = []
    for layout, seed in zip(layouts, seeds, strict=True):
        c = DoughCell(CellConfig(), seed=seed)
        c.reset(layout, seed=seed)
        singles.append(c)
    batch = BatchedDoughCell(len(singles), CellConfig(device="cuda"))
    for i, c in enumerate(singles):
        batch.restore(c.snapshot(), env=i)
    assert batch._n_particles[0] != batch._n_particles[1]  # padded particle rows (mass 0) in env 0 or 1
    reports = batch.step(actions)
    assert reports[0].contact and not reports[1].contact and reports[2].contact
    for i, c in enumerate(singles):
        ref = c.step(actions[i])
        assert reports[i].contact == ref.contact and reports[i].motion_substeps == ref.motion_substeps
        # The batch simulates the union of the substeps any env needs, so the far env also relaxes a little
        # during the others' substeps; the same bounds as the CPU batched test (tests/sim/test_cell.py).
        np.testing.assert_allclose(batch.particles(i), c.particles(), atol=2e-3)
        assert abs(batch.dough_area(i) - c.dough_area()) / c.dough_area() < 0.01
    # env 2 is env 0's twin (same state and action): equal up to the atomics' summation order, whose rounding
    # differences grow like those between the CPU and CUDA paths (test_cuda_steps_match_cpu_steps)
    twin = np.linalg.norm(batch.particles(2) - batch.particles(0), axis=1)
    assert twin.max() < 2e-3 and twin.mean() < 2e-4, (twin.max(), twin.mean())
    images = batch.render()
    assert images.shape[0] == 3 and images.dtype == np.uint8
