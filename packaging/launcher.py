"""Entry point of the PyInstaller bundle: point the studio at its bundled resources, then run.

numba compiles the studio's kernels on the first run (≈ 1–2 min on 2 cores) and caches them in
the user's cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``, ``six-primary-studio/numba``): the
bundle's own folder may be read-only (installed under /opt), and its cache must not be shared
with a development install's ``__pycache__``.
"""

import multiprocessing
import os
import sys
from pathlib import Path

if getattr(sys, "frozen", False):
    base = Path(sys._MEIPASS)  # noqa: SLF001 (PyInstaller's folder of the bundled files)
    os.environ.setdefault("STUDIO_RESOURCES", str(base / "resources"))
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    os.environ.setdefault("NUMBA_CACHE_DIR", str(cache / "six-primary-studio" / "numba"))

if __name__ == "__main__":
    multiprocessing.freeze_support()   # a frozen app's process workers start through here
    from studio.cli import main

    sys.exit(main())
