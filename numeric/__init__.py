"""Shared numeric plumbing of the pure packages (`controller`, `drivers`' plant): no I/O, no
project imports, so both may use it without depending on each other."""
