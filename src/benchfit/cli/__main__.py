import sys

from benchfit.cli import main

if __name__ == "__main__":  # not when a spawned process (compiling ahead) imports the parent's main module
    sys.exit(main())
