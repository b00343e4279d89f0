"""`python -m workcell.launch FILE`: the launcher's command line, workcell.cli.launch."""
import signal
import sys

from workcell.cli.launch import main

try:
    sys.exit(main())
except KeyboardInterrupt:  # Ctrl-C before anything was started
    sys.exit(128 + signal.SIGINT)
