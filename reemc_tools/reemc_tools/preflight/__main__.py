import sys

from reemc_tools.preflight.cli import main

sys.exit(main())
