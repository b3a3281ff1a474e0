"""`python -m common.cli`: the `instructionet` command without the installed script."""

import sys

from common.cli import main

sys.exit(main())
