import sys

from workcell.cli.demo import main

sys.exit(main())
