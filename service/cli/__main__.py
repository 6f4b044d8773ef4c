"""`python -m service.cli ...`: the same as the installed `nxt-balance` command."""
import sys

from . import main

sys.exit(main())
