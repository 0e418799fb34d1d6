"""Six-primary facial capture studio.

Packages: ``studio.core`` (science, pure functions), ``studio.engine`` (jobs on worker threads),
``studio.gui`` (the only package that imports Qt), ``studio.cli`` (the ``studio`` command).
"""

__version__ = "0.1.0"
