import sys

from cylsweep.cli import main

sys.exit(main())
