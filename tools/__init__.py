"""Developer and CI tooling that does not ship with the bridge (not in the wheel)."""
