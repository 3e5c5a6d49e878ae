"""`python -m tools.vcan ... -- CMD`: run CMD with vcan0 up."""

import sys

from tools.vcan.launch import main

sys.exit(main(sys.argv[1:]))
