"""`python -m jaxkin`: the same as the `jaxkin` command."""

import sys

from ._cli.main import main

sys.exit(main())
