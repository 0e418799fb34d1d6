"""The stereo/mesh viewer panel (pyvistaqt): :mod:`panel` binds :class:`studio.app.viewer.ViewerModel`
to the 3-D view (:mod:`scene`) and the take's timeline (:mod:`timeline`)."""
