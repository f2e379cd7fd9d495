"""Patient-specific shape fitting: the shape model fitted to a CT or a segmented surface.

Section 2.1 of Mangado et al. 2018: the SSM as a shape prior registered to a clinical CT
(100–400 µm voxels), so that a detailed patient cochlea comes without manual segmentation.

- :func:`fit_ct` — a CT (NIfTI, NRRD, MetaImage, DICOM): find the cochlea, its fluid/bone
  boundary, then the pose and the mode weights.
- :func:`fit_surface` — a segmented surface of a cochlea or a scala tympani, any
  connectivity: rigid and shape fit by surface distance.
- :func:`synthetic_ct` — a synthetic CT of a shape-model instance with its truth (tests).
- :func:`read_step_surface` — a STEP (CAD) surface sampled face by face (the MHH mean
  scala tympani).
- :func:`build_model_from_segmentations` — a shape model from uncorresponded segmentations
  (the registration behind ``cimodel ssm build --segmentations``).
- :func:`write_fit` / :func:`load_fit` — the fit folder (``cochlea.stl``, ``fit.json``,
  ``landmarks.json``, ``slices.png``, ``report.html``).
"""

from ._result import FitResult, load_fit, surface_distances, write_fit
from .correspondence import build_model_from_segmentations, correspond_surface, label_image_surface
from .ct import check_image, find_cochlea, fit_ct, read_image
from .step import read_step_surface
from .surface import fit_surface
from .synthetic import SyntheticCT, random_pose, synthetic_ct

__all__ = [
    "FitResult",
    "SyntheticCT",
    "build_model_from_segmentations",
    "correspond_surface",
    "check_image",
    "find_cochlea",
    "fit_ct",
    "fit_surface",
    "label_image_surface",
    "load_fit",
    "random_pose",
    "read_image",
    "read_step_surface",
    "surface_distances",
    "synthetic_ct",
    "write_fit",
]
