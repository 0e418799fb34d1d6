"""Entry point of the PyInstaller bundle: point the studio at its bundled resources, then run."""

import os
import sys
from pathlib import Path

if getattr(sys, "frozen", False):
    base = Path(sys._MEIPASS)  # noqa: SLF001 (PyInstaller's extraction folder)
    os.environ.setdefault("STUDIO_RESOURCES", str(base / "resources"))
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path.home() / ".cache" / "six-primary-studio" / "numba"))

from studio.cli import main  # noqa: E402

sys.exit(main())
