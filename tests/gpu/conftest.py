"""GPU tests: CUDA against the CPU path on small cases (see docs/gpu.md).

Every test here is marked ``gpu``; the default run deselects them (``-m 'not gpu and not hardware'`` in
pyproject's addopts), and ``python -m pytest tests/gpu -m gpu`` runs them. Without a CUDA device they skip, and a
test whose module needs a package the machine lacks (warp-lang, LeRobot, diffusers, OpenCV) skips naming it.
"""

from __future__ import annotations

import pytest
import torch


@pytest.fixture
def cuda() -> torch.device:
    """The CUDA device; skips the test without one."""
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device (torch.cuda.is_available() is False)")
    return torch.device("cuda")


@pytest.fixture
def ieee_fp32(cuda: torch.device):
    """Full float32 matrix products and convolutions on CUDA for one test.

    cuDNN runs float32 convolutions in TF32 by default on Ampere and newer (10-bit mantissa, ~1e-3 relative
    error), which would swamp the float32 tolerances of a CPU comparison; the precision is restored afterwards.
    """
    matmul = torch.backends.cuda.matmul
    conv = getattr(torch.backends.cudnn, "conv", None)
    if conv is not None and hasattr(matmul, "fp32_precision"):  # PyTorch >= 2.9 (Inductor reads this API)
        saved = (matmul.fp32_precision, conv.fp32_precision)
        matmul.fp32_precision = "ieee"
        conv.fp32_precision = "ieee"
        yield
        matmul.fp32_precision, conv.fp32_precision = saved
    else:
        saved = (matmul.allow_tf32, torch.backends.cudnn.allow_tf32)
        matmul.allow_tf32 = False
        torch.backends.cudnn.allow_tf32 = False
        yield
        matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
