"""The ``lerobot-dough`` commands: one module per command; the domain packages are libraries."""
