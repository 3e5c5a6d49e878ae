"""The emulator's own errors, so it needs no helper of the config loader to refuse a setting."""

from __future__ import annotations

from configs import ConfigError


class EmulatorError(ConfigError):
    """A config setting the emulated drives refuse. It is a ConfigError, since the setting came
    from the run's config: a command reports it as one (its one line, exit 2), and the
    `sr800sim` bus as a can.CanInitializationError."""

    def __init__(self, key: str, problem: str) -> None:
        super().__init__(f"config key {key!r}: {problem}")
