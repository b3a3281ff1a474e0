"""`python -m cli`: the `instructionet` command without the installed script."""

import sys

from cli import main

sys.exit(main())
