"""torch.optim's Adam / AdamW update written out on the optimiser's own state, for the compiled IQL step.

``optimizer.step()`` breaks a compiled graph (PyTorch does so on purpose); ``adam_update_`` is the same rule as
plain tensor operations, so it compiles into the gradient step's graph while the optimiser's state (and its
``state_dict``) stays torch.optim's.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


def supports_adam_update(optimizer: torch.optim.Optimizer) -> bool:
    """Whether ``adam_update_`` is this optimiser's update rule (plain Adam / AdamW, any lr, betas, eps and
    weight decay; not amsgrad, maximize or differentiable)."""
    if type(optimizer) not in (torch.optim.Adam, torch.optim.AdamW):
        return False
    return not any(
        g.get("amsgrad") or g.get("maximize") or g.get("differentiable") for g in optimizer.param_groups
    )


def init_adam_state(optimizer: torch.optim.Optimizer) -> None:
    """Create the state ``torch.optim.Adam`` creates on its first step, for parameters that have none yet."""
    for group in optimizer.param_groups:
        for p in group["params"]:
            state = optimizer.state[p]
            if not state:
                step_device = p.device if group.get("fused") or group.get("capturable") else "cpu"
                state["step"] = torch.zeros((), dtype=torch.float32, device=step_device)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)


def steps_in_lockstep(optimizer: torch.optim.Optimizer) -> bool:
    """Whether the parameters of each group have taken the same number of steps (one host read, once)."""
    for group in optimizer.param_groups:
        steps = {float(optimizer.state[p]["step"]) for p in group["params"]}
        if len(steps) > 1:
            return False
    return True


def adam_bias_corrections(optimizer: torch.optim.Optimizer) -> Tensor:
    """``[[lr / (1 - beta1^t), sqrt(1 - beta2^t), lr], ...]`` per parameter group for the coming step ``t``.

    Computed before the compiled step and passed in: inside the graph, the compiler would recompute the two
    powers for every vector of every parameter (a fifth of Adam's time on a CPU). Each group's parameters
    share one step count (``adam_update_`` advances them together). The rate travels as a tensor too, so a
    learning-rate schedule changes no constant of the compiled graph (no recompiling). Step counts on the
    CPU (torch's default) are read there, in double precision as torch.optim does; device-side ones
    (``capturable``) stay there.
    """
    device = optimizer.param_groups[0]["params"][0].device
    rows = []
    for group in optimizer.param_groups:
        step = optimizer.state[group["params"][0]]["step"]
        beta1, beta2 = group["betas"]
        if step.device.type == "cpu":
            t = float(step) + 1
            rows.append(torch.tensor([group["lr"] / (1 - beta1**t), (1 - beta2**t) ** 0.5, group["lr"]]))
        else:
            t = step + 1
            lr = torch.as_tensor(group["lr"], dtype=step.dtype, device=step.device)
            rows.append(torch.stack([lr / (1 - beta1**t), (1 - beta2**t).sqrt(), lr]))
    return torch.stack(rows).to(device, torch.float32)


@dataclass(frozen=True)
class AdamGroup:
    """A parameter group's fixed settings, read once: a compiled step that read ``param_groups`` itself
    would guard on every entry of the group, its learning rate included, and recompile whenever a
    schedule changes it (the rate comes in with ``adam_bias_corrections`` instead)."""

    params: tuple[Tensor, ...]
    betas: tuple[float, float]
    eps: float
    weight_decay: float
    decoupled: bool


def adam_groups(optimizer: torch.optim.Optimizer) -> list[AdamGroup]:
    """``optimizer``'s parameter groups as ``AdamGroup`` (in ``param_groups`` order)."""
    return [
        AdamGroup(
            params=tuple(group["params"]),
            betas=tuple(group["betas"]),
            eps=group["eps"],
            weight_decay=group["weight_decay"],
            decoupled=type(optimizer) is torch.optim.AdamW
            or bool(group.get("decoupled_weight_decay", False)),
        )
        for group in optimizer.param_groups
    ]


def adam_update_(
    optimizer: torch.optim.Optimizer,
    grads: list[Tensor],
    corrections: Tensor,
    groups: list[AdamGroup] | None = None,
) -> None:
    """One Adam / AdamW step of ``optimizer`` with ``grads`` (in ``param_groups`` order) and this step's
    ``adam_bias_corrections``, in place on the parameters and the optimiser's own state (``step``,
    ``exp_avg``, ``exp_avg_sq``): torch.optim's rule. A compiled caller passes its ``adam_groups``, read
    once outside the graph."""
    grad_iter = iter(grads)
    groups = adam_groups(optimizer) if groups is None else groups
    for group, (step_size, bias2_sqrt, lr) in zip(groups, corrections, strict=True):
        (beta1, beta2), eps, decay = group.betas, group.eps, group.weight_decay
        for p in group.params:
            state, g = optimizer.state[p], next(grad_iter)
            if decay and group.decoupled:
                p.mul_(1 - lr * decay)
            elif decay:
                g = g + decay * p
            state["step"].add_(1)
            state["exp_avg"].lerp_(g, 1 - beta1)
            state["exp_avg_sq"].mul_(beta2).addcmul_(g, g, value=1 - beta2)
            p.sub_(state["exp_avg"] / (state["exp_avg_sq"].sqrt() / bias2_sqrt + eps) * step_size)
