"""One IQL gradient step of the fast trainer: the loss, its gradients, clipping, Adam and the target update.

Two implementations of the same step:

* eager: ``loss.backward()`` and the optimiser, as lerobot-train does it;
* compiled (``compile=True``): the gradients come from ``torch.func.grad_and_value`` over the policy's
  trainable parameters instead of the autograd engine, and an Adam / AdamW optimiser's update is written out
  on its own state tensors (``adam_update_``), so that ``torch.compile`` sees the forward, the backward, the
  clipping, Adam and the target update as one graph. On a small MLP policy the eager step is dominated by the
  per-operation cost of a few hundred small operations, which this removes; the matrix products stay.
  ``optimizer.step()`` itself would break the graph twice (PyTorch does so on purpose around it), and each
  resumed graph re-checks its guards on every parameter and optimiser state: about 0.5 ms a step here.

Both use the caller's optimiser and its state, so the parameter and optimiser-state layout (and the
checkpoints) is the same.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from lerobot_dough.policies.iql.modeling_iql import IQLPolicy
from lerobot_dough.training.adam import (
    adam_bias_corrections,
    adam_groups,
    adam_update_,
    init_adam_state,
    steps_in_lockstep,
    supports_adam_update,
)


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
        self.in_graph_adam = False
        if self.functional:
            self._loss = _Loss(policy)
            self.named = {n: p for n, p in self._loss.named_parameters() if p.requires_grad}
            optimised = {id(p) for p in self.params}
            if optimised != {id(p) for p in self.named.values()}:
                raise ValueError(
                    "the optimiser must hold exactly the policy's trainable parameters for the compiled step."
                )
            self._grad_and_loss = torch.func.grad_and_value(self._functional_loss, has_aux=True)
            # Adam written out in the graph; any other optimiser runs its own step (and breaks the graph).
            self.in_graph_adam = supports_adam_update(optimizer)
            if self.in_graph_adam:
                init_adam_state(optimizer)
                self.in_graph_adam = steps_in_lockstep(optimizer)
            if self.in_graph_adam:
                names = {id(p): name for name, p in self.named.items()}
                self._adam_order = [names[id(p)] for p in self.params]
                self._adam_groups = adam_groups(optimizer)
            self._step = self._functional_step
            if compile:
                # Dynamo keys compiled code by the function's code object, shared by every TrainStep: after
                # cache_size_limit (8) steps built in one process (say, a worker training several runs) it
                # silently runs the step eager, ~10x slower. A new TrainStep compiles afresh instead.
                torch._dynamo.reset()
            if compile and compile_mode == "default":
                # imports Inductor
                from lerobot_dough.training.compile_passes import (
                    UnfuseBiasAddmm,
                    skip_module_structure_guards,
                )

                options = {
                    "post_grad_custom_post_pass": UnfuseBiasAddmm(),
                    "guard_filter_fn": skip_module_structure_guards,
                }
                self._step = torch.compile(self._functional_step, options=options)
            elif compile:  # torch.compile takes a mode or options, not both
                self._step = torch.compile(self._functional_step, mode=compile_mode)

    @property
    def metric_names(self) -> list[str]:
        return [*IQLPolicy.METRICS, *(["grad_norm"] if self.clip > 0 else [])]

    def __call__(self, *batch: Tensor) -> Tensor:
        if not self.functional:
            return self._step(*batch)
        # torch.func.grad differentiates inside; outside it, nothing needs an autograd graph.
        with torch.no_grad():
            corrections = adam_bias_corrections(self.optimizer) if self.in_graph_adam else None
            return self._step(corrections, *batch)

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

    def _functional_step(self, adam_corrections: Tensor | None, *batch: Tensor) -> Tensor:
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
        if adam_corrections is not None:
            adam_update_(
                self.optimizer,
                [grads[name] for name in self._adam_order],
                adam_corrections,
                self._adam_groups,
            )
        else:
            for name, p in self.named.items():
                p.grad = grads[name]
            self.optimizer.step()
        self.policy.update()
        return metrics
