import sys

from reemc_tools.identify.cli import main

sys.exit(main())
