"""Inductor graph passes for the compiled IQL step (imported only when compiling: Inductor is slow to import).

Private PyTorch API: ``torch._inductor.custom_graph_pass`` (``CustomGraphPass``, ``get_hash_for_files``), the
only way to hand Inductor a post-grad graph pass (its ``post_grad_custom_post_pass`` option) that its FX graph
cache can key on; and Dynamo's guard entries (``guard_type``, ``orig_guard.source``) for ``guard_filter_fn``.
Both may change between PyTorch releases; the compiled-step tests (tests/policies/test_iql_train_step.py)
catch it.
"""

from __future__ import annotations

import torch
from torch._inductor.custom_graph_pass import CustomGraphPass, get_hash_for_files


class UnfuseBiasAddmm(CustomGraphPass):
    """Inductor post-grad pass: ``addmm(b, x, w)`` -> ``mm(x, w) + b`` on the CPU.

    The bias add then fuses into the kernel that follows (LayerNorm, ReLU) instead of ATen's addmm copying
    the broadcast bias into its output first. Inductor makes this rewrite itself only on GPUs.
    """

    def __call__(self, graph: torch.fx.Graph) -> None:
        aten = torch.ops.aten
        for node in list(graph.nodes):
            if node.op != "call_function" or node.target is not aten.addmm.default or node.kwargs:
                continue
            if node.meta["val"].device.type != "cpu":
                continue
            bias, x, w = node.args
            with graph.inserting_before(node):
                mm = graph.call_function(aten.mm.default, (x, w))
                add = graph.call_function(aten.add.Tensor, (mm, bias))
            mm.meta, add.meta = dict(node.meta), dict(node.meta)  # both have the addmm's shape and dtype
            node.replace_all_uses_with(add)
            graph.erase_node(node)

    def uuid(self) -> bytes:
        return get_hash_for_files((__file__,))


#: Guards on the structure of the policy's modules: that their hook dicts stay empty, their attribute dicts
#: keep their keys and no instance attribute shadows a class one. About 1100 of the step's 1500 guards.
_MODULE_STRUCTURE_GUARDS = frozenset(
    {"EMPTY_NN_MODULE_HOOKS_DICT", "DICT_KEYS_MATCH", "NOT_PRESENT_IN_GENERIC_DICT"}
)


def skip_module_structure_guards(entries: list) -> list[bool]:
    """``guard_filter_fn`` for the compiled step: keep every guard but the module-structure ones.

    Dynamo checks each guard before every call; these are a twentieth of the CPU step. The kept guards still
    cover the modules' types, their constant attributes (the config, ``training``), every tensor and the
    optimiser's hyper-parameters, so another policy or config in the same process compiles its own graph.
    What is no longer seen: hooks registered, or attributes added to a module, after the step was compiled
    (narrower than ``torch.compiler.skip_guard_on_all_nn_modules_unsafe``, which also drops those).
    """
    return [
        not (
            entry.guard_type in _MODULE_STRUCTURE_GUARDS
            and entry.orig_guard.source.is_unspecialized_nn_module()
        )
        for entry in entries
    ]
