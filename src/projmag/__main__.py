import sys

from projmag.cli import main

sys.exit(main())
