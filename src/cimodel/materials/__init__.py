"""Electrical materials of the volume model and the stimulation protocol.

Material tables map label names (``bone``, ``cochlea``, ``silicone``, ``contact_1`` …
``contact_12``) to resistivity (Ω·m) and conductivity (S/m); the default is Table 1 of
Mangado et al. (``"mangado2018"``).
"""

from .tables import (
    BUILTIN_TABLES,
    MODEL_LABELS,
    N_CHANNELS,
    Material,
    MaterialTable,
    Stimulation,
    contact_label,
    load_material_table,
    material_table,
)

__all__ = [
    "Material",
    "MaterialTable",
    "Stimulation",
    "MODEL_LABELS",
    "N_CHANNELS",
    "BUILTIN_TABLES",
    "material_table",
    "load_material_table",
    "contact_label",
]
