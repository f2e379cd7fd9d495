"""Synthetic CT images of shape-model cochleae, with the truth kept for comparison.

Used by the tests and the benchmark of :func:`cimodel.fit.fit_ct`: an SSM instance is put
in a random pose, voxelised finely (fluid dark, the otic capsule bright, soft tissue around),
blurred with a Gaussian CT point-spread function, sampled at the CT voxel size and given
Gaussian noise.

What is synthetic, honestly: the intensities are three flat classes (no air of the middle
ear, no vessels, no beam hardening or streaks), the otic capsule is an ellipsoid around the
lumen, the PSF is a Gaussian and the noise white. The lumen (scala tympani and scala
vestibuli together, as the shape model's ``lumen``) is a closed fluid space; the thin
membranes inside it are invisible on clinical CT and are not drawn.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
import SimpleITK as sitk
from scipy import ndimage
from scipy.spatial.transform import Rotation
from scipy.special import erf

from .._validation import check_positive, check_range
from ..anatomy.generator import Cochlea
from ..errors import ConfigError
from ..geometry.vtk_objects import polydata, pyvista
from ..ssm import default_model

__all__ = ["SyntheticCT", "synthetic_ct", "random_pose", "FLUID_HU", "BONE_HU", "SOFT_TISSUE_HU"]

logger = logging.getLogger(__name__)

#: Attenuation of the classes (Hounsfield units): perilymph, otic capsule, soft tissue.
FLUID_HU = 10.0
BONE_HU = 1800.0
SOFT_TISSUE_HU = 40.0

#: Fine voxel size (mm) at which the lumen is drawn before the PSF and the sampling.
_FINE_MM = 0.04


@dataclass(frozen=True, repr=False)
class SyntheticCT:
    """A synthetic CT and its truth.

    Attributes
    ----------
    image : SimpleITK.Image
        3D float32 image in HU, with spacing, origin and direction (physical mm).
    truth : Cochlea
        The cochlea drawn, in the image's physical coordinates.
    weights : (k,) float
        Its mode weights (SD units).
    pose : (4, 4) float
        Model coordinates -> image physical coordinates (rigid).
    voxel_mm, psf_fwhm_mm, noise_hu : float
        The CT settings used.
    seed : int
    """

    image: object
    truth: Cochlea
    weights: np.ndarray
    pose: np.ndarray
    voxel_mm: float
    psf_fwhm_mm: float
    noise_hu: float
    seed: int

    def __repr__(self) -> str:
        return (f"SyntheticCT(size={self.image.GetSize()}, voxel_mm={self.voxel_mm}, "
                f"psf_fwhm_mm={self.psf_fwhm_mm}, noise_hu={self.noise_hu}, seed={self.seed})")


def random_pose(rng: np.random.Generator, max_rotation_deg: float, max_translation_mm: float) -> np.ndarray:
    """A random rigid 4×4 matrix: a rotation of up to ``max_rotation_deg`` about a random axis
    and a translation of up to ``max_translation_mm`` in a random direction."""
    axis = rng.standard_normal(3)
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(rng.uniform(0.0, max_rotation_deg))
    r = Rotation.from_rotvec(angle * axis).as_matrix()
    d = rng.standard_normal(3)
    t = d / np.linalg.norm(d) * rng.uniform(0.0, max_translation_mm)
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def default_psf_fwhm(voxel_mm: float) -> float:
    """The PSF width used when none is given: twice the voxel, at least 0.3 mm.

    Clinical multi-slice CT of the temporal bone resolves about 0.5–0.8 mm (FWHM) and is
    reconstructed at voxels of about half that; flat-panel CT reaches about 0.3 mm.
    """
    return max(0.3, 2.0 * float(voxel_mm))


def _fine_lumen_fraction(lumen_pv, lo: np.ndarray, hi: np.ndarray, h: float):
    """Binary lumen mask on a fine grid covering ``[lo, hi]`` (physical mm)."""
    pv = pyvista()
    dims = np.ceil((hi - lo) / h).astype(int) + 1
    ref = pv.ImageData(dimensions=tuple(int(d) for d in dims), spacing=(h, h, h), origin=tuple(lo))
    mask = lumen_pv.voxelize_binary_mask(reference_volume=ref, foreground_value=1, background_value=0)
    arr = np.asarray(mask.point_data["mask"], dtype=np.float32).reshape(dims[::-1])  # (z, y, x)
    return arr


def synthetic_ct(
    model=None,
    weights=None,
    *,
    seed: int = 0,
    voxel_mm: float = 0.3,
    psf_fwhm_mm: float | None = None,
    noise_hu: float = 60.0,
    max_rotation_deg: float = 15.0,
    max_translation_mm: float = 2.0,
    margin_mm: float = 3.0,
) -> SyntheticCT:
    """A synthetic CT of a shape-model instance in a random pose.

    Parameters
    ----------
    model : ShapeModel, optional
        Default: the shipped model.
    weights : (k,) float, optional
        Mode weights (SD units); default: drawn with ``model.sample_weights(seed)``.
    seed : int
        Seeds the weights (if not given), the pose, the image origin and the noise.
    voxel_mm : float
        Isotropic voxel size (mm), 0.05–1.0.
    psf_fwhm_mm : float, optional
        Full width at half maximum of the Gaussian point-spread function (mm); default
        :func:`default_psf_fwhm`. The voxel's own box average is added to it.
    noise_hu : float
        Standard deviation of the white Gaussian noise (HU), >= 0.
    max_rotation_deg, max_translation_mm : float
        Bounds of the random pose applied to the model.
    margin_mm : float
        Soft tissue around the otic capsule ellipsoid in the field of view (mm).

    Returns
    -------
    SyntheticCT
    """
    check_range(voxel_mm, "voxel_mm", 0.05, 1.0, unit="mm")
    check_range(noise_hu, "noise_hu", 0.0, 1000.0, unit="HU")
    check_range(max_rotation_deg, "max_rotation_deg", 0.0, 180.0, unit="deg")
    check_range(max_translation_mm, "max_translation_mm", 0.0, 50.0, unit="mm")
    check_positive(margin_mm, "margin_mm", unit="mm")
    fwhm = default_psf_fwhm(voxel_mm) if psf_fwhm_mm is None else check_range(psf_fwhm_mm, "psf_fwhm_mm", 0.0, 5.0, unit="mm")
    model = default_model() if model is None else model
    rng = np.random.default_rng(int(seed))
    w = model.sample_weights(rng) if weights is None else model.check_weights(weights)
    pose = random_pose(rng, max_rotation_deg, max_translation_mm)
    cochlea = model.instance(w)
    truth = _transform_cochlea(cochlea, pose)
    lumen = truth.lumen

    # The field of view: the otic capsule ellipsoid (enclosing the lumen's box with 0.8 mm
    # of bone at least) plus soft tissue, on a grid with a random sub-voxel origin.
    lo_l, hi_l = lumen.points.min(axis=0), lumen.points.max(axis=0)
    centre = 0.5 * (lo_l + hi_l)
    semi = np.sqrt(3.0) * (0.5 * (hi_l - lo_l) + 0.3) + 0.8
    lo = centre - semi - margin_mm + rng.uniform(-0.5, 0.5, 3)
    hi = centre + semi + margin_mm + rng.uniform(-0.5, 0.5, 3)
    size = np.ceil((hi - lo) / voxel_mm).astype(int) + 1
    origin = lo
    # voxel centres (physical), axis order (z, y, x) for arrays
    xs = [origin[a] + voxel_mm * np.arange(size[a]) for a in range(3)]

    sigma = np.sqrt((fwhm / 2.3548) ** 2 + voxel_mm**2 / 12.0)  # PSF + the voxel's box
    # bone vs soft tissue: the ellipsoid, edge smoothed by the PSF (erf of a distance proxy)
    zz, yy, xx = np.meshgrid(xs[2], xs[1], xs[0], indexing="ij")
    rho = np.sqrt(((xx - centre[0]) / semi[0]) ** 2 + ((yy - centre[1]) / semi[1]) ** 2
                  + ((zz - centre[2]) / semi[2]) ** 2)
    dist = (rho - 1.0) * semi.min()
    bone_frac = 0.5 * (1.0 - erf(dist / (np.sqrt(2.0) * sigma)))
    img = SOFT_TISSUE_HU + (BONE_HU - SOFT_TISSUE_HU) * bone_frac

    # the lumen: drawn at a fine grid, blurred there, then sampled at the voxel centres
    h = min(_FINE_MM, voxel_mm / 2.0)
    pad = 4.0 * sigma + 2 * h
    flo, fhi = lo_l - pad, hi_l + pad
    frac = _fine_lumen_fraction(polydata(lumen), flo, fhi, h)
    blurred = ndimage.gaussian_filter(frac, sigma / h, mode="constant", truncate=4.0)
    # sample: voxel centres in fine-grid index coordinates (z, y, x)
    inside = [(xs[a] >= flo[a]) & (xs[a] <= flo[a] + h * (frac.shape[2 - a] - 1)) for a in range(3)]
    ix = [(xs[a][inside[a]] - flo[a]) / h for a in range(3)]
    gz, gy, gx = np.meshgrid(ix[2], ix[1], ix[0], indexing="ij")
    sampled = ndimage.map_coordinates(blurred, [gz.ravel(), gy.ravel(), gx.ravel()], order=1).reshape(gz.shape)
    sub = np.ix_(inside[2], inside[1], inside[0])
    img[sub] = img[sub] + (FLUID_HU - BONE_HU) * sampled
    if noise_hu > 0:
        img = img + rng.normal(0.0, noise_hu, img.shape)
    image = sitk.GetImageFromArray(img.astype(np.float32))
    image.SetSpacing((float(voxel_mm),) * 3)
    image.SetOrigin(tuple(float(v) for v in origin))
    logger.info("synthetic CT: %s voxels of %.2f mm, PSF FWHM %.2f mm, noise %.0f HU",
                image.GetSize(), voxel_mm, fwhm, noise_hu)
    return SyntheticCT(image=image, truth=truth, weights=w, pose=pose, voxel_mm=float(voxel_mm),
                       psf_fwhm_mm=float(fwhm), noise_hu=float(noise_hu), seed=int(seed))


def _transform_cochlea(cochlea: Cochlea, matrix: np.ndarray) -> Cochlea:
    """The cochlea moved by a 4×4 matrix (surfaces and landmarks)."""
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (4, 4):
        raise ConfigError(f"matrix: expected shape (4, 4), got {m.shape}")
    lms = {k: v @ m[:3, :3].T + m[:3, 3] for k, v in cochlea.landmarks.items()}
    # the round window normal is a point (centre + normal): moved as a point, it stays a
    # unit offset from the moved centre since the matrix is rigid
    return replace(cochlea, lumen=cochlea.lumen.transformed(m),
                   scala_tympani=cochlea.scala_tympani.transformed(m), landmarks=lms)
