"""The bridge: loop, pacing, real-time setup, safety, logging, offline tools, CLI."""
