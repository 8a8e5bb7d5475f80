"""Learn gaits for a vibrating soft tensegrity robot by trial and error.

After Rieffel & Mouret, "Adaptive and Resilient Soft Tensegrity Robots", Soft Robotics 2018.
"""

from __future__ import annotations

__version__ = "0.1.0"


class TensegrityError(Exception):
    """Base of every error this package raises on purpose."""
