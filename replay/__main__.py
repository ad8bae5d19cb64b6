import sys

from gbe_filters.replay.cli import main

sys.exit(main())
