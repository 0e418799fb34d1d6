"""Geometry from the stereo pairs: rectification, matching of the clear and the filtered view,
dual-colour clouds, their merge and the mesh of each flash (thesis ch. 5.6). Qt-free.

Entry points: :class:`studio.reconstruct.pipeline.Reconstructor` (one flash at a time) and the
engine step :func:`studio.reconstruct.steps.reconstruct_take`; the frames and cameras come through
one adapter, :mod:`studio.reconstruct.sources`. See docs/reconstruction.md.
"""
