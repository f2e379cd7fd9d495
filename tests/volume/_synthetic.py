"""Synthetic implanted cochlea of realistic size for the volume-meshing tests (numpy only).

* cochlea: a tube swept along a spiral of 2.5 turns (spiral radius 4 -> 1 mm, rise 3 mm,
  tube radius 0.8 -> 0.4 mm, 32 nodes around, staggered rings), closed by two flat caps
  triangulated on concentric rings (no fans). The basal cap is the face region
  ``"round_window"``.
* electrode: a carrier tube (radius 0.4 -> 0.25 mm from base to tip, 24 nodes around) that
  follows the lateral wall at a set gap, blends to the tube centre near the base and leaves
  straight through the basal cap, tilted 14 deg to the cap normal, ending 2 mm outside with
  a flat cap; a half-sphere tip. Contacts are full ring bands (0.3 mm long, 0.06 mm thick,
  1.8 mm pitch) built into the same structured grid: their outer face is a piece of the
  carrier surface, the inner tube at ``r - t`` and two end annuli are the contact/silicone
  interface, so the nodes are shared by construction.

``retraction`` pulls the array out along its path (the tip and the contacts move basally),
which is how a partial insertion with contacts outside the cochlea is made.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from cimodel.geometry.surface import TriSurface
from cimodel.volume.surfaces import ElectrodeSurface, ModelSurfaces

TURNS = 2.5
THETA_MAX = 2.0 * np.pi * TURNS
N_COCHLEA = 32
N_CARRIER = 24


@dataclass(frozen=True)
class SyntheticCase:
    """The synthetic model and what the tests need to know about it.

    Attributes
    ----------
    surfaces : ModelSurfaces
    rw_point : (3,) float, mm
        Centre of the round-window cap.
    rw_normal : (3,) float
        Outward unit normal of the round-window cap.
    band_depth : (n_contacts, 2) float, mm
        Distance inside the round-window plane, along the carrier centreline, of the
        basal and apical edge of every contact band (negative: outside).
    """

    surfaces: ModelSurfaces
    rw_point: np.ndarray
    rw_normal: np.ndarray
    band_depth: np.ndarray


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _spiral(theta: np.ndarray) -> np.ndarray:
    r = 4.0 - 3.0 * theta / THETA_MAX
    return np.stack([r * np.cos(theta), r * np.sin(theta), 3.0 * theta / THETA_MAX], axis=-1)


def _tube_radius(theta: np.ndarray) -> np.ndarray:
    return 0.8 - 0.4 * theta / THETA_MAX


def _frames(curve: np.ndarray, up_hint: np.ndarray | None = None) -> np.ndarray:
    """Rotation-minimising frames ``(n, 3, 3)`` with columns ``[t, n1, n2]`` (double reflection)."""
    d = np.gradient(curve, axis=0)
    t = d / np.linalg.norm(d, axis=1, keepdims=True)
    n = len(curve)
    frames = np.zeros((n, 3, 3))
    ref = np.array([0.0, 0.0, 1.0]) if up_hint is None else up_hint
    n1 = ref - (ref @ t[0]) * t[0]
    n1 /= np.linalg.norm(n1)
    frames[0] = np.column_stack([t[0], n1, np.cross(t[0], n1)])
    for i in range(n - 1):
        v1 = curve[i + 1] - curve[i]
        c1 = v1 @ v1
        r_l = frames[i, :, 1] - (2.0 / c1) * (v1 @ frames[i, :, 1]) * v1
        t_l = t[i] - (2.0 / c1) * (v1 @ t[i]) * v1
        v2 = t[i + 1] - t_l
        c2 = v2 @ v2
        r_n = r_l - (2.0 / c2) * (v2 @ r_l) * v2 if c2 > 1e-30 else r_l
        r_n -= (r_n @ t[i + 1]) * t[i + 1]
        r_n /= np.linalg.norm(r_n)
        frames[i + 1] = np.column_stack([t[i + 1], r_n, np.cross(t[i + 1], r_n)])
    return frames


def _stations(breaks: list[float], spacing) -> np.ndarray:
    """Stations between sorted break points, graded so that each step is near ``spacing(x)``."""
    out = [breaks[0]]
    for a, b in zip(breaks[:-1], breaks[1:], strict=True):
        if b - a <= 1e-9:
            continue
        x = np.linspace(a, b, 401)
        dens = 1.0 / np.asarray(spacing(x), dtype=float)
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (dens[1:] + dens[:-1]) * np.diff(x))])
        n = max(1, int(np.ceil(cum[-1] - 1e-9)))
        out.extend(np.interp(np.linspace(0.0, cum[-1], n + 1)[1:], cum, x).tolist())
        out[-1] = b
    return np.asarray(out)


def _rings(centres, frames, radii, n_around, offsets) -> np.ndarray:
    """Ring points ``(n_st, n_around, 3)``: centre + r (cos a n1 + sin a n2)."""
    a = 2.0 * np.pi * np.arange(n_around)[None, :] / n_around + offsets[:, None]
    n1, n2 = frames[:, None, :, 1], frames[:, None, :, 2]
    return centres[:, None, :] + radii[:, None, None] * (
        np.cos(a)[..., None] * n1 + np.sin(a)[..., None] * n2
    )


def _strip(ring_a: np.ndarray, ring_b: np.ndarray, n: int, b_ahead: bool) -> np.ndarray:
    """Triangles between two index rings of ``n`` nodes; ring b is rotated by +-half a step."""
    j = np.arange(n)
    jp = (j + 1) % n
    if b_ahead:  # b[j] lies between a[j] and a[j+1]
        t1 = np.stack([ring_a[j], ring_a[jp], ring_b[j]], axis=1)
        t2 = np.stack([ring_a[jp], ring_b[jp], ring_b[j]], axis=1)
    else:  # b[j] lies between a[j-1] and a[j]
        t1 = np.stack([ring_a[j], ring_a[jp], ring_b[jp]], axis=1)
        t2 = np.stack([ring_a[j], ring_b[jp], ring_b[j]], axis=1)
    return np.concatenate([t1, t2])


def _tube_faces(index: np.ndarray, stagger: np.ndarray) -> np.ndarray:
    """Faces of a structured tube ``index (n_st, n_around)`` with per-station stagger flags."""
    n = index.shape[1]
    out = [
        _strip(index[i], index[i + 1], n, b_ahead=bool(stagger[i + 1] > stagger[i]))
        for i in range(len(index) - 1)
    ]
    return np.concatenate(out)


def _disk(n_outer: int, offset: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Concentric-ring disk: unit-free 2D points (outer ring first, angles as the tube) and
    Delaunay triangles. Returns ``(points (k, 2) in units of radius, tris (t, 3))``."""
    n_rings = max(1, int(round(n_outer / (np.pi * np.sqrt(3.0)))))
    pts = [np.zeros((0, 2))]
    for j in range(n_rings, 0, -1):
        rho = j / n_rings
        nj = n_outer if j == n_rings else max(3, int(round(n_outer * rho)))
        off = offset if j == n_rings else offset + (np.pi / nj) * (j % 2)
        a = off + 2.0 * np.pi * np.arange(nj) / nj
        pts.append(rho * np.column_stack([np.cos(a), np.sin(a)]))
    pts.append(np.zeros((1, 2)))
    p2 = np.concatenate(pts)
    tri = Delaunay(p2).simplices.astype(np.int64)
    return p2, tri


def _oriented(points: np.ndarray, faces: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Flip faces whose normal has a negative component along ``direction`` (per face)."""
    a, b, c = (points[faces[:, i]] for i in range(3))
    nrm = np.cross(b - a, c - a)
    flip = np.einsum("ij,ij->i", nrm, np.broadcast_to(direction, nrm.shape)) < 0
    out = faces.copy()
    out[flip] = out[flip][:, ::-1]
    return out


class _Builder:
    """Accumulates points and faces (with bodies) of one surface."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.bodies: list[np.ndarray] = []
        self.n = 0

    def add_points(self, p: np.ndarray) -> np.ndarray:
        shape = p.shape[:-1]
        self.points.append(p.reshape(-1, 3))
        idx = self.n + np.arange(int(np.prod(shape)))
        self.n += len(idx)
        return idx.reshape(shape)

    def add_faces(self, f: np.ndarray, direction: np.ndarray, bodies=(0, 0)) -> None:
        pts = np.concatenate(self.points)
        self.faces.append(_oriented(pts, f, direction))
        self.bodies.append(np.tile(np.asarray(bodies, dtype=np.int64), (len(f), 1)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.concatenate(self.points),
            np.concatenate(self.faces),
            np.concatenate(self.bodies),
        )


def _radial(points, faces, centres_of_face) -> np.ndarray:
    cen = points[faces].mean(axis=1)
    return cen - centres_of_face


def _cap(builder: _Builder, ring_idx, centre, frame, radius, offset, n, normal, bodies=(0, 0)):
    p2, tri = _disk(n, offset, 1.0)
    n1, n2 = frame[:, 1], frame[:, 2]
    p3 = centre + radius * (p2[:, :1] * n1 + p2[:, 1:] * n2)
    inner = builder.add_points(p3[n:])
    idx = np.concatenate([ring_idx, inner])
    builder.add_faces(idx[tri], normal, bodies)


def _dome(builder: _Builder, ring_idx, centre, frame, radius, offset, n, bodies):
    """Half-sphere closing a tube end; the 2D ring disk is mapped azimuthally."""
    n_rings = max(2, int(round(n / 4)))
    pts = []
    for j in range(n_rings - 1, 0, -1):
        psi = 0.5 * np.pi * j / n_rings
        nj = max(3, int(round(n * np.sin(psi))))
        a = offset + (np.pi / nj) * (j % 2) + 2.0 * np.pi * np.arange(nj) / nj
        pts.append(np.column_stack([np.full(nj, psi), a]))
    pts.append(np.array([[0.0, 0.0]]))
    pa = np.concatenate(pts)
    a_eq = offset + 2.0 * np.pi * np.arange(n) / n
    pa = np.concatenate([np.column_stack([np.full(n, 0.5 * np.pi), a_eq]), pa])
    p2 = pa[:, :1] * np.column_stack([np.cos(pa[:, 1]), np.sin(pa[:, 1])])
    tri = Delaunay(p2).simplices.astype(np.int64)
    t, n1, n2 = frame[:, 0], frame[:, 1], frame[:, 2]
    psi, a = pa[n:, 0:1], pa[n:, 1:2]
    p3 = centre + radius * (np.sin(psi) * (np.cos(a) * n1 + np.sin(a) * n2) + np.cos(psi) * t)
    inner = builder.add_points(p3)
    idx = np.concatenate([ring_idx, inner])
    pts_all = np.concatenate(builder.points)
    builder.add_faces(idx[tri], pts_all[idx[tri]].mean(axis=1) - centre, bodies)


def cochlea_surface() -> TriSurface:
    """The spiral cochlear lumen with its flat caps; region ``"round_window"`` = basal cap."""
    dense = np.linspace(0.0, THETA_MAX, 20001)
    c = _spiral(dense)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    r_of_s = lambda x: np.interp(x, s, _tube_radius(dense))  # noqa: E731
    st = _stations([0.0, s[-1]], lambda x: np.sqrt(3) / 2 * 2 * np.pi * r_of_s(x) / N_COCHLEA)
    theta = np.interp(st, s, dense)
    centres = _spiral(theta)
    frames = _frames(centres)
    radii = _tube_radius(theta)
    stagger = (np.arange(len(st)) % 2).astype(float)
    offsets = stagger * np.pi / N_COCHLEA
    b = _Builder()
    idx = b.add_points(_rings(centres, frames, radii, N_COCHLEA, offsets))
    tube = _tube_faces(idx, stagger)
    pts = np.concatenate(b.points)
    fi = np.repeat(np.arange(len(st) - 1), 2 * N_COCHLEA)
    cen_face = 0.5 * (centres[fi] + centres[fi + 1])
    b.add_faces(tube, _radial(pts, tube, cen_face))
    n_tube = sum(len(f) for f in b.faces)
    _cap(b, idx[0], centres[0], frames[0], radii[0], offsets[0], N_COCHLEA, -frames[0][:, 0])
    n_base = sum(len(f) for f in b.faces)
    _cap(b, idx[-1], centres[-1], frames[-1], radii[-1], offsets[-1], N_COCHLEA, frames[-1][:, 0])
    points, faces, _ = b.arrays()
    return TriSurface(points, faces, regions={"round_window": np.arange(n_tube, n_base)})


def implanted_cochlea(
    *,
    gap: float = 0.1,
    retraction: float = 0.0,
    n_contacts: int = 12,
    pitch: float = 1.8,
    band_length: float = 0.3,
    thickness: float = 0.06,
    tilt_deg: float = 14.0,
    basal_depth: float = 1.0,
    tip_length: float = 2.0,
    contact_channel: np.ndarray | None = None,
) -> SyntheticCase:
    """Build the synthetic implanted cochlea.

    Parameters
    ----------
    gap : float, mm
        Nominal gap between the carrier and the lateral wall (negative: the carrier
        pierces the wall, an invalid input).
    retraction : float, mm
        How far the array is pulled out along its path from the full insertion.
    n_contacts, pitch, band_length, thickness : contact layout (mm).
    tilt_deg : float
        Angle between the straight extra-cochlear part and the round-window normal. That
        part is 2 mm long, or longer if the retraction moves contacts further out.
    basal_depth : float, mm
        Depth of the basal edge of the most basal contact for ``retraction = 0``.
    tip_length : float, mm
        Carrier length apical of contact 1.
    contact_channel : (n_contacts,) int, optional
        Channel of every contact (default ``1 .. n_contacts``).
    """
    cochlea = cochlea_surface()
    span = (n_contacts - 1) * pitch + band_length
    depth = tip_length + span + basal_depth - retraction  # centreline length inside
    # --- centreline: inside part parametrised by theta, straight outside part
    th = np.linspace(0.0, 1.6 * 2.0 * np.pi, 10001)
    sp = _spiral(th)
    fr = _frames(sp)
    t0, n2_0 = fr[0][:, 0], fr[0][:, 2]
    tilt = np.radians(tilt_deg)
    d_in = np.cos(tilt) * t0 + np.sin(tilt) * n2_0
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(sp, axis=0), axis=1))])
    # carrier radius as a function of distance from the tip; first pass: tip from u
    r_c_of_tip = lambda x: 0.25 + 0.15 * np.clip(x / 24.0, 0.0, 1.0)  # noqa: E731
    r_c = r_c_of_tip(depth - u)
    # radial direction in the spiral plane -> lateral side of the tube
    e_r = np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])
    lat = e_r - np.einsum("ij,ij->i", e_r, fr[:, :, 0])[:, None] * fr[:, :, 0]
    lat /= np.linalg.norm(lat, axis=1, keepdims=True)
    off = _tube_radius(th) - gap - r_c
    w = _smoothstep(th / 1.5)
    q = sp + (w * off)[:, None] * lat
    line = sp[0] + u[:, None] * d_in
    bl = 1.0 - _smoothstep(th / 0.2)
    inside = (1.0 - bl)[:, None] * q + bl[:, None] * line
    s_in = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(inside, axis=0), axis=1))])
    # extra-cochlear length: 2 mm, or more so that every band is on the array
    l_out = max(2.0, retraction - basal_depth + 0.7)
    n_out = int(np.ceil(l_out / 0.01))
    out = sp[0] - np.linspace(l_out, 0.0, n_out + 1)[:-1, None] * d_in
    path = np.concatenate([out, inside])
    sig_path = np.concatenate([np.linspace(0.0, l_out, n_out + 1)[:-1], l_out + s_in])
    sig_rw = l_out
    sig_tip = sig_rw + depth
    if sig_tip >= sig_path[-1]:
        raise ValueError("synthetic: insertion deeper than the built path")

    def at(sig):
        return np.column_stack([np.interp(sig, sig_path, path[:, i]) for i in range(3)])

    # --- stations: band edges are exact station positions
    band_apical = sig_tip - tip_length - pitch * np.arange(n_contacts)  # sigma of apical edge
    band_basal = band_apical - band_length
    breaks = sorted({0.0, sig_tip, *band_apical.tolist(), *band_basal.tolist()})
    r_of_sig = lambda x: r_c_of_tip(sig_tip - np.asarray(x))  # noqa: E731
    spacing = lambda x: np.sqrt(3) / 2 * 2 * np.pi * r_of_sig(x) / N_CARRIER  # noqa: E731
    st = _stations(breaks, spacing)
    fine = np.linspace(0.0, sig_tip, int(sig_tip / 0.01) + 1)
    fr_fine = _frames(at(fine), up_hint=n2_0)
    pick = np.clip(np.round(st / (fine[1] - fine[0])).astype(int), 0, len(fine) - 1)
    centres = at(st)
    tan = at(np.minimum(st + 1e-4, sig_tip)) - at(np.maximum(st - 1e-4, 0.0))
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    n1 = fr_fine[pick][:, :, 1]
    n1 = n1 - np.einsum("ij,ij->i", n1, tan)[:, None] * tan
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    frames = np.stack([tan, n1, np.cross(tan, n1)], axis=2)
    radii = r_of_sig(st)
    stagger = (np.arange(len(st)) % 2).astype(float)
    offsets = stagger * np.pi / N_CARRIER

    b = _Builder()
    outer = b.add_points(_rings(centres, frames, radii, N_CARRIER, offsets))
    pts = np.concatenate(b.points)
    # body of each lateral strip: contact k between its band stations, else silicone
    strip_body = np.ones(len(st) - 1, dtype=np.int64)
    band_st = []
    for k in range(n_contacts):
        i0 = int(np.argmin(np.abs(st - band_basal[k])))
        i1 = int(np.argmin(np.abs(st - band_apical[k])))
        strip_body[i0:i1] = 2 + k
        band_st.append((i0, i1))
    for i in range(len(st) - 1):
        f = _strip(outer[i], outer[i + 1], N_CARRIER, bool(stagger[i + 1] > stagger[i]))
        cen = 0.5 * (centres[i] + centres[i + 1])
        b.add_faces(f, _radial(pts, f, cen), (strip_body[i], 0))
    for k, (i0, i1) in enumerate(band_st):
        rng = np.arange(i0, i1 + 1)
        inner = b.add_points(
            _rings(centres[rng], frames[rng], radii[rng] - thickness, N_CARRIER, offsets[rng])
        )
        pts = np.concatenate(b.points)
        for j in range(len(rng) - 1):
            i = rng[j]
            f = _strip(inner[j], inner[j + 1], N_CARRIER, bool(stagger[i + 1] > stagger[i]))
            cen = 0.5 * (centres[i] + centres[i + 1])
            b.add_faces(f, -_radial(pts, f, cen), (2 + k, 1))
        for j, i, sgn in ((0, i0, -1.0), (len(rng) - 1, i1, 1.0)):
            f = _strip(outer[i], inner[j], N_CARRIER, b_ahead=False)
            # quads between same-angle rings: split a[j], a[j+1], b[j+1] / a[j], b[j+1], b[j]
            b.add_faces(f, sgn * frames[i][:, 0], (2 + k, 1))
    _cap(
        b,
        outer[0],
        centres[0],
        frames[0],
        radii[0],
        offsets[0],
        N_CARRIER,
        -frames[0][:, 0],
        (1, 0),
    )
    _dome(b, outer[-1], centres[-1], frames[-1], radii[-1], offsets[-1], N_CARRIER, (1, 0))
    points, faces, bodies = b.arrays()
    # depth of the band edges inside the round-window plane (along the centreline)
    band_depth = np.column_stack([band_basal - sig_rw, band_apical - sig_rw])
    electrode = ElectrodeSurface(points, faces, bodies, contact_channel=contact_channel)
    rw = cochlea.regions["round_window"]
    a, bb, cc = (cochlea.points[cochlea.faces[rw, i]] for i in range(3))
    nrm = np.cross(bb - a, cc - a).sum(axis=0)
    return SyntheticCase(
        surfaces=ModelSurfaces(cochlea, electrode),
        rw_point=sp[0],
        rw_normal=nrm / np.linalg.norm(nrm),
        band_depth=band_depth,
    )
