"""Everything that touches the CAN wire: bus opening, protocol codecs, the SR-800 emulator."""
