"""IQL training outside ``lerobot-train``: ``lerobot-dough train`` and ``lerobot-dough pretrain``.

The policy itself (``lerobot_dough.policies.iql``: config, model, processors) is all that ``lerobot-eval``
and ``lerobot-train`` load; this package holds what only training needs:

- ``fast_train``: ``lerobot-dough train``, the fast IQL trainer (tensor replay buffer, one-graph step);
- ``replay_buffer``, ``features``: its pre-processed frames on the device, the frozen encoder's cached
  features;
- ``train_step``, ``adam``, ``compile_passes``: its gradient step, eager or compiled with Adam written out;
- ``train_args``: ``lerobot-train``'s ``--policy.type`` and config files for ``lerobot-dough train``;
- ``gym_eval``: returns in a gymnasium env at each evaluation (state-only datasets);
- ``pretrain``: ``lerobot-dough pretrain``, contrastive pre-training of the image encoder;
- ``data``: the ``--dataset.*`` options and dataset opening both trainers share.

Nothing is imported here, so ``adam`` (torch only) loads without LeRobot.
"""
