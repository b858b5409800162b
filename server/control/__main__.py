"""``python -m server.control INSTANCE``: the control process (see ``server.control.process``)."""

import sys

from server.control.process import main

sys.exit(main())
