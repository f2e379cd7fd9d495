"""cimodel: automatic patient-specific finite-element models of the implanted human cochlea.

The stages, data flowing one way: anatomy (a parametric cochlea and its statistical shape
model), insertion of the electrode array, nerve fibres, the volume model and its export.
All points are ``(n, 3) float64`` in millimetres; cells are 0-based.
"""

import logging

from ._version import __version__

logging.getLogger(__name__).addHandler(logging.NullHandler())

__all__ = ["__version__"]
