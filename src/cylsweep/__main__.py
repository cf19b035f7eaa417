import sys

from cylsweep.cli.main import main

sys.exit(main())
