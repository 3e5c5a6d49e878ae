"""What became of a joint's encoder sample in a cycle: the vocabulary the hardware interface
(drivers/hardware.py) reports in and the controllers (controller/base.py's Samples) read. It
lives here, below both, because neither package may import the other."""

FRESH, MISSING, LATE, REJECTED = 0, 1, 2, 3
SAMPLE_KINDS = ("fresh", "missing", "late", "rejected")   # names by code, for logs and reports
