"""`python -m hil`: the same command as `hil`."""

import sys

from hil.entry import main

sys.exit(main())
