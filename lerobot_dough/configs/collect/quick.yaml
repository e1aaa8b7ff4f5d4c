# `lerobot-dough collect --preset=quick`: 1 session of the 5 goals, 4 steps each, on the fast-fidelity cell.
# The fields of lerobot_dough.dataset.collect.CollectPreset; --num_sessions / --num_episodes, --max_steps and
# --fidelity override them.
sessions: 1
max_steps: 4
fidelity: fast
