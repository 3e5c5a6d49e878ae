"""What reads a log, after the run: inspect (summary.py), analysis, plot, compare, replay,
export, recover. Reads through log/; never imports runtime/."""
