"""A real SocketCAN vcan0 for the tests: natively, or inside User-Mode Linux (docs/vcan.md)."""
