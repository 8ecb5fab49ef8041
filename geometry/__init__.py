"""Camera and multi-view geometry: pure math plus rig.json loading.

Depends on numpy and OpenCV only; nothing else of swarmtrack.
"""

from geometry.builders import look_at_camera, parallel_stereo_rig
from geometry.camera import Camera
from geometry.epipolar import epipolar_distances, fundamental_matrix
from geometry.errors import InputError, located
from geometry.rig import Rig, load_rig, rig_from_dict, rig_to_dict, save_rig
from geometry.triangulation import stereo_depth, triangulate, triangulation_covariance

__all__ = [
    "Camera",
    "InputError",
    "Rig",
    "epipolar_distances",
    "fundamental_matrix",
    "load_rig",
    "located",
    "look_at_camera",
    "parallel_stereo_rig",
    "rig_from_dict",
    "rig_to_dict",
    "save_rig",
    "stereo_depth",
    "triangulate",
    "triangulation_covariance",
]
