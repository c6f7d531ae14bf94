"""musclemotion: layered anatomical animation from Acclaim ASF/AMC motion capture.

Pipeline (each layer imports only the ones before it):
read (:mod:`musclemotion.acclaim`) -> skeleton and motion (:mod:`musclemotion.skeleton`,
:mod:`musclemotion.motion`) -> kinematics (:mod:`musclemotion.kinematics`) -> anatomy
(:mod:`musclemotion.anatomy`) -> muscles (:mod:`musclemotion.muscles`) -> geometry
(:mod:`musclemotion.geometry`) -> outputs (:mod:`musclemotion.render`,
:mod:`musclemotion.export`, :mod:`musclemotion.view`) -> command line
(:mod:`musclemotion.cli`).
"""

__version__ = "0.1.0"
