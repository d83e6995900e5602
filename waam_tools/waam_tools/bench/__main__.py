"""`python -m waam_tools.bench`: the same as `waam bench`."""
import sys

from waam_tools.bench import main

sys.exit(main())
