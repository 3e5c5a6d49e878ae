"""`hil sweep`: grids and Monte Carlo of lockstep runs on the local cores or a Dask cluster
(docs/sweep.md). spec -> points, executor -> rows (point.run_point is `hil run` + `hil
inspect`), journal -> resumable, table/report -> results.csv, results.parquet, summary."""
