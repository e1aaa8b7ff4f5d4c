# `lerobot-dough collect --preset=thesis`: 24 sessions of the 5 goals, 100 steps each: 120 episodes (the
# thesis collected 116 episodes, 7250 transitions).
# The fields of lerobot_dough.dataset.collect.CollectPreset; --num_sessions / --num_episodes, --max_steps and
# --fidelity override them.
sessions: 24
max_steps: 100
fidelity: fast
