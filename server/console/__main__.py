"""``python -m server.console INSTANCE [--standby]``: the console process (see ``server.console.process``)."""

import sys

from server.console.process import main

sys.exit(main())
