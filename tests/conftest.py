"""Settings for the whole suite.

Hypothesis keeps drawing new examples on every run (what it finds is a real bug), but with
no per-example deadline: a wall-clock threshold on a shared 2-core machine fails for the
machine's load, not the code's (timing belongs in bench/). A failure prints the blob that
replays it (`@reproduce_failure`), so one seen only in CI can be rerun here."""

from hypothesis import settings

settings.register_profile("suite", deadline=None, print_blob=True)
settings.load_profile("suite")
