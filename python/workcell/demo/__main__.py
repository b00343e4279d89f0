import sys

from workcell.demo import main

sys.exit(main())
