"""The bridge's imperative shell: the `hil` CLI (cli.py) and three rooms.

- `runtime/`: a run on a bus — assembly (run.py), the control cycle (loop.py), pacing, safety
  trips, real-time setup, `hil emulate`, `hil doctor`;
- `log/`: what a run writes — the cycle record, the log's channels, the shared-memory ring,
  the writer process, MCAP I/O;
- `offline/`: what reads a log — inspect, analysis, plot, compare, replay, export, recover.

`log/` imports neither other room; `offline/` and `runtime/` do not import each other
(tests/test_layout.py). Below hil/ sit drivers/, controller/, numeric/ and configs/.
"""
