"""Everything that touches the CAN wire: bus opening, protocol codecs, the CANopen master and
its hardware interface in SI units (hardware.py: what the loop reads and writes), the SR-800
emulator."""
