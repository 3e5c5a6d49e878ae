"""`hil tune`: Optuna over each controller's parameters on training scenarios, with the same
trial budget for every controller, run by the sweep engine; then the best of each on
held-out scenarios (docs/sweep.md, "hil tune")."""
