import sys

from lightlab.cli import main

sys.exit(main())
