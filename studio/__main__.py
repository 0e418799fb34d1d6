import sys

from studio.cli import main

# guarded: Dask's worker processes are spawned and re-import the main module as __mp_main__
if __name__ == "__main__":
    sys.exit(main())
