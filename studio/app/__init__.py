"""The application layer: Qt-free models and runners that the GUI and the CLI both drive.

A rule of the application (a review verdict, an inspector mode, the session's step states) lives
here once; widgets in :mod:`studio.gui` only bind to these models, and the CLI calls the same
functions. Models emit psygnal signals on the thread that changed them (see each class).
"""
