"""The rig panel, one widget per concern: connection, lights, strobe, cameras, takes, rig log.

:mod:`studio.gui.rig.panel` composes them and owns the client; the take sequence is
:class:`studio.rig.takes.TakeRunner`'s, the take list and its names :class:`studio.app.studio.StudioModel`'s.
"""
