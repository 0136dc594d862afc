"""vinemap: vineyard segmentation from aerial imagery into robot-ready maps."""

__version__ = "0.1.0"

from .errors import *  # noqa: F401,F403,E402
