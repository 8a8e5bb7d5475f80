"""Vision: what a webcam over the floor needs to measure the robot in 3-D.

markers.py     the marker set on the robot, the markers on the floor, the ChArUco calibration
               board, and the printable sheet of all three at their exact size
calibration.py the camera's intrinsics and lens distortion from views of the board
locate.py      marker detection, the floor's pose, the robot's pose on the floor
sources.py     where frames come from: a V4L2 webcam, a video file, an MJPEG stream, a folder
struts.py      the robot's pose from its cards and feet, with struts that roll, and its doubt
checks.py      what `tensegrity camera check` decides of a setup
overlay.py     the frames annotated with what was found, and a trial's video

The tracker (trackers/camera.py) runs these on every frame; the simulated webcam
(sim/camera.py) renders the same markers, so the same code measures both.
OpenCV (opencv-python-headless) is an extra: pip install 'tensegrity[camera]'.
"""

from __future__ import annotations

from .. import TensegrityError

#: the marker family: ArUco 4x4 (6x6 modules with the border), the largest modules for a size,
#: so the smallest markers a 13-cm robot can carry stay readable at 20-30 px
DICTIONARY = "DICT_4X4_50"


class VisionError(TensegrityError):
    """A camera, calibration or marker problem, said in words."""


def load_cv2():
    """OpenCV, or a VisionError saying how to install it."""
    try:
        import cv2
    except ImportError as e:
        raise VisionError(
            "the camera tracker needs OpenCV: pip install 'tensegrity[camera]' "
            "(opencv-python-headless)"
        ) from e
    if not hasattr(cv2, "aruco"):
        raise VisionError(
            f"this OpenCV ({cv2.__version__}) has no aruco module; "
            "install opencv-python-headless >= 4.7"
        )
    return cv2


def dictionary():
    cv2 = load_cv2()
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, DICTIONARY))
