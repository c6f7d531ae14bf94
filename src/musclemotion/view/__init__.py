"""The interactive browser viewer (viser): :class:`~musclemotion.view.server.Viewer`.

``from musclemotion.view.server import Viewer`` needs viser (``musclemotion[view]``);
:mod:`musclemotion.view.model` (grouping, quaternions, curves, cameras) needs only numpy.
"""
