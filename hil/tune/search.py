"""One controller's search: an Optuna study with a TPE sampler of a fixed seed, asked a batch
of trials at a time and told their scores in trial order.

The batch is the spec's, not the executor's width, and the sampler sees only told trials:
so the trials asked are a function of the spec alone, whatever the workers or the order in
which runs finish, and a resumed tune asks the very same trials again (and finds their runs
in the journal).
"""

from __future__ import annotations

from typing import Any

import optuna

from hil.tune.spec import Study


class Search:
    def __init__(self, study: Study, seed: int) -> None:
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # a line per trial otherwise
        sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
        self.study = study
        self._optuna = optuna.create_study(direction="minimize", sampler=sampler)
        self._space = {p.key: optuna.distributions.FloatDistribution(p.low, p.high, log=p.log)
                       for p in study.space}
        if study.start is not None:
            self._optuna.enqueue_trial(study.start)

    def ask(self) -> tuple[optuna.Trial, dict[str, float]]:
        trial = self._optuna.ask(self._space)
        return trial, dict(trial.params)

    def tell(self, trial: optuna.Trial, value: float) -> None:
        self._optuna.tell(trial, value)

    def best(self) -> dict[str, Any]:
        """The best trial told: its number, score and parameters (the first of equal scores)."""
        trial = self._optuna.best_trial
        return {"trial": trial.number, "objective": trial.value, "params": dict(trial.params)}
