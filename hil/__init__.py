"""The bridge's imperative shell: the `hil` CLI (entry.py, cli.py) and six rooms.

- `runtime/`: a run on a bus — assembly (run.py), the control cycle (loop.py), pacing, safety
  trips, real-time setup, `hil emulate`, `hil doctor`;
- `log/`: what a run writes — the cycle record, the log's channels, the shared-memory rings,
  the loop's side of logging and the writer process, MCAP I/O, the live feed;
- `offline/`: what reads a log — inspect, analysis, plot, compare, replay, export, recover,
  view;
- `live/`: the Foxglove WebSocket server of `--live` and `hil view`, fed channels it is given;
- `sweep/`: `hil sweep` — many lockstep runs on the local cores or a Dask cluster, one row each;
- `tune/`: `hil tune` — Optuna over the controllers' parameters, run by the sweep's engine.

`log/` imports neither `runtime/` nor `offline/`; `offline/` and `runtime/` do not import each
other; `live/` imports no other room; `sweep/` uses only `hil.runtime.run` and
`hil.offline.summary`, `tune/` only `sweep/`, and only the CLI imports either
(tests/test_layout.py). Below hil/ sit drivers/, controller/, numeric/ and configs/.
"""

__version__ = "0.1.0"  # the distribution's (pyproject.toml reads it from here)
