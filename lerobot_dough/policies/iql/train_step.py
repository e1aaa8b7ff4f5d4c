"""One IQL gradient step of the fast trainer: the loss, its gradients, clipping, Adam and the target update.

Two implementations of the same step:

* eager: ``loss.backward()`` and the optimiser, as lerobot-train does it;
* compiled (``compile=True``): the gradients come from ``torch.func.grad_and_value`` over the policy's
  trainable parameters instead of the autograd engine, so that ``torch.compile`` sees the forward, the
  backward, the clipping and the target update as graphs it can fuse (the optimiser step stays its own graph:
  PyTorch breaks the graph around it on purpose). On a small MLP policy the eager step is dominated by the
  per-operation cost of a few hundred small operations, which this removes; the matrix products stay.

Both use the caller's optimiser, so the parameter and optimiser-state layout (and the checkpoints) is the same.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from lerobot_dough.policies.iql.modeling_iql import IQLPolicy


class _Loss(nn.Module):
    """The policy's IQL loss as a module forward, so ``torch.func.functional_call`` can swap its parameters."""

    def __init__(self, policy: IQLPolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, *batch: Tensor) -> tuple[Tensor, Tensor]:
        loss, metrics = self.policy.compute_loss(*batch, update_reward_bound=False)
        return loss, torch.stack(list(metrics.values()))


class TrainStep:
    """``step(obs, next_obs, action, reward, done)`` -> this step's metrics (``IQLPolicy.METRICS`` and, with
    gradient clipping, the gradient norm) as one detached tensor; updates the policy in place."""

    def __init__(
        self,
        policy: IQLPolicy,
        optimizer: torch.optim.Optimizer,
        grad_clip_norm: float = 0.0,
        compile: bool = False,
        compile_mode: str = "default",
        functional: bool | None = None,
    ) -> None:
        """``functional`` (default: ``compile``) takes the gradients with ``torch.func``; ``compile`` then
        compiles that step (the eager autograd step is the faster one uncompiled)."""
        self.policy = policy
        self.optimizer = optimizer
        self.clip = float(grad_clip_norm)
        self.params = [p for group in optimizer.param_groups for p in group["params"]]
        self.functional = compile if functional is None else functional
        if compile and not self.functional:
            raise ValueError("compile=True needs the functional step (functional=True).")
        self._step: Callable[..., Tensor] = self._eager_step
        if self.functional:
            self._loss = _Loss(policy)
            self.named = {n: p for n, p in self._loss.named_parameters() if p.requires_grad}
            optimised = {id(p) for p in self.params}
            if optimised != {id(p) for p in self.named.values()}:
                raise ValueError(
                    "the optimiser must hold exactly the policy's trainable parameters for the compiled step."
                )
            self._grad_and_loss = torch.func.grad_and_value(self._functional_loss, has_aux=True)
            self._step = (
                torch.compile(self._functional_step, mode=compile_mode) if compile else self._functional_step
            )

    @property
    def metric_names(self) -> list[str]:
        return [*IQLPolicy.METRICS, *(["grad_norm"] if self.clip > 0 else [])]

    def __call__(self, *batch: Tensor) -> Tensor:
        if not self.functional:
            return self._step(*batch)
        # torch.func.grad differentiates inside; outside it, nothing needs an autograd graph.
        with torch.no_grad():
            return self._step(*batch)

    def _eager_step(self, *batch: Tensor) -> Tensor:
        loss, metrics = self.policy.compute_loss(*batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        metrics = torch.stack(list(metrics.values()))
        if self.clip > 0:
            grad_norm = torch.nn.utils.clip_grad_norm_(self.params, self.clip, foreach=True)
            metrics = torch.cat([metrics, grad_norm[None]])
        self.optimizer.step()
        self.policy.update()
        return metrics.detach()

    def _functional_loss(self, params: dict[str, Tensor], *batch: Tensor) -> tuple[Tensor, Tensor]:
        return torch.func.functional_call(self._loss, params, batch)

    def _functional_step(self, *batch: Tensor) -> Tensor:
        self.policy.track_reward_bound(batch[3])
        grads, (_, metrics) = self._grad_and_loss(self.named, *batch)
        if self.clip > 0:
            # clip_grad_norm_'s rule, written out so that it fuses into the gradient graph (the library call
            # breaks the graph: one more compiled region and guard check per step).
            norm = torch.linalg.vector_norm(
                torch.stack([torch.linalg.vector_norm(g) for g in grads.values()])
            )
            scale = torch.clamp(self.clip / (norm + 1e-6), max=1.0)
            grads = {name: g * scale for name, g in grads.items()}
            metrics = torch.cat([metrics, norm[None]])
        for name, p in self.named.items():
            p.grad = grads[name]
        self.optimizer.step()
        self.policy.update()
        return metrics
