"""The thesis's evaluation protocol (6.3) and the whole experiment (5.3, Table 5.1) as commands."""
