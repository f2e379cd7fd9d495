"""Electrical materials of the volume model and the stimulation protocol.

Material tables map label names (``bone``, ``cochlea``, ``silicone``, ``contact_1`` …
``contact_12``) to resistivity (Ω·m) and conductivity (S/m); the default is Table 1 of
Mangado et al. (``"mangado2018"``). The public names are listed once, in the ``__all__`` of
:mod:`cimodel.materials.tables`.
"""

from .tables import *  # noqa: F403
from .tables import __all__ as __all__
