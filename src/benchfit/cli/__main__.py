import sys

from benchfit.cli import main

sys.exit(main())
