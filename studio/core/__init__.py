"""The science: spectra, skin model, six-primary model, chromophore inversion, filter advisor.

Pure functions and small classes over numpy arrays. Imports no Qt (tests/test_architecture.py).
"""
