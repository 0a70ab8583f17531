"""An articulated 3D hand as MRI-like volumes, with ground truth (Heap 1998, §6.2.1, §6.2.7).

The thesis trained its 3D hand model on 8 MR scans of a real hand: 256x256x20 voxels, 1 mm in
`x` and `y`, 2.4 mm in `z`, bright tissue and marrow, darker bone (§6.2.1, Fig. 6.1). Here a
synthetic hand made of exact primitives stands in for the hand, so the surface, every vertex's
true position and the pose are known.

**Geometry** (the *hand frame*, mm): a palm and five digits lying flat in the `x-y` plane,
fingers along `-y`, the thumb on the `-x` side, the palm facing `-z`.

- Palm: a rounded rectangle in the plane `z = 0` (half-extents 33 x 38 mm, corners rounded by
  15 mm) swept by a 12 mm ball: 90 x 100 x 24 mm. Its signed distance is exact (the distance
  to a planar convex set, minus the ball's radius).
- Four fingers (index, middle, ring, little) of three capsules each (proximal, middle,
  distal; radii 6.5-9 mm, 73-95 mm from knuckle to tip centre), rooted at knuckles inside the
  palm and fanned slightly apart at rest so that no background is hidden between them.
- The thumb: three capsules (metacarpal, proximal, distal) from a base in the palm's thenar
  region, leaving the palm's `-x` side.

Parts are numbered: 0 the palm, `1 + 3 f + s` segment `s` (0 proximal .. 2 distal) of finger
`f` (0 index .. 3 little), 13-15 the thumb's segments.

**Placement.** World coordinates are the volume's (`x`, `y`, `z`) voxel coordinates of the
1 mm grid: `world = scale * hand + centre`. The default, `scale = 1`,
`centre = (127.5, 127.5, 23.5)`, is the thesis's 256x256x48 volume (array shape
`(48, 256, 256)`); `hand3d_placement(shape)` gives the placement for other volume shapes (the
hand scaled with the volume). Every public function takes `scale=` and `centre=`.

**Pose** (`Hand3DPose`, radians / mm): per finger an in-plane abduction (positive towards the
little finger, `+x`) and three flexions (positive bends towards the palm, `-z`); the thumb's
abduction (positive towards the palm) and three flexions; a global rotation vector (axis
times angle, about the hand frame's origin) and translation (mm in the hand frame).

The template mesh ("a mesh drawn on a glove", §6.2.7) lives in `_hand3d_template.py`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import (
    ArrayIn,
    Checked,
    as_float_array,
    check_finite,
    check_key,
    check_positive_float,
)

N_PARTS = 16
PALM_CORE = (33.0, 38.0)  # half-extents of the palm's planar core rectangle
PALM_CORNER = 15.0  # in-plane corner radius of the core
PALM_RADIUS = 12.0  # the sweeping ball: half the palm's thickness
PALM_CENTRE = (0.0, 45.0, 0.0)
KNUCKLES = ((-32.0, 11.0, 0.0), (-11.0, 5.0, 0.0), (10.0, 7.0, 0.0), (30.0, 14.0, 0.0))
FINGER_FAN = tuple(math.radians(a) for a in (-8.0, -2.0, 4.0, 11.0))  # rest directions
FINGER_LENGTHS = ((42.0, 25.0, 20.0), (46.0, 28.0, 21.0), (43.0, 27.0, 20.0), (34.0, 21.0, 18.0))
FINGER_RADII = ((9.0, 8.5, 8.0), (9.0, 8.5, 8.0), (8.5, 8.0, 7.5), (7.5, 7.0, 6.5))
THUMB_BASE = (-25.0, 62.0, 0.0)
THUMB_FAN = math.radians(-50.0)
THUMB_LENGTHS = (40.0, 30.0, 25.0)
THUMB_RADII = (10.5, 9.5, 8.5)
DEFAULT_SHAPE = (48, 256, 256)
DIGITS = ("index", "middle", "ring", "little", "thumb")


class Hand3DPose(NamedTuple):
    """The hand's joint angles (radians) and global rigid pose (see the module docstring).

    **Fields:**
    - `abduction`: `(4,)` in-plane spread of index, middle, ring, little (positive to `+x`).
    - `flexion`: `(4, 3)` bending at each finger's three joints (positive towards the palm).
    - `thumb_abduction`: `()` the thumb's in-plane swing at its base (positive into the palm).
    - `thumb_flexion`: `(3,)` bending at the thumb's three joints (positive towards the palm).
    - `rotation`: `(3,)` global rotation vector (axis x angle) about the hand frame's origin.
    - `translation`: `(3,)` global translation, mm in the hand frame.
    """

    abduction: ArrayIn = (0.0, 0.0, 0.0, 0.0)
    flexion: ArrayIn = ((0.0, 0.0, 0.0),) * 4
    thumb_abduction: ArrayIn = 0.0
    thumb_flexion: ArrayIn = (0.0, 0.0, 0.0)
    rotation: ArrayIn = (0.0, 0.0, 0.0)
    translation: ArrayIn = (0.0, 0.0, 0.0)


_POSE_SHAPES = {
    "abduction": (4,), "flexion": (4, 3), "thumb_abduction": (), "thumb_flexion": (3,),
    "rotation": (3,), "translation": (3,),
}


def _deg(*a):
    return tuple(math.radians(v) for v in a)


#: Named poses of the synthetic scans (the thesis had 8 scans "in various poses", §6.2.1).
#: Deterministic constants; pose 0 is the rest pose (all zero: identity part transforms).
#: Poses that bend digits towards the palm (`-z`) are shifted up to stay inside 48 mm.
HAND3D_POSES: dict[str, Hand3DPose] = {
    "rest": Hand3DPose(),
    "spread": Hand3DPose(abduction=_deg(-10, -3, 5, 12), thumb_abduction=math.radians(-12)),
    "closed": Hand3DPose(abduction=_deg(2.5, 0.5, -2, -4), thumb_abduction=math.radians(10)),
    "thumb_in": Hand3DPose(thumb_abduction=math.radians(12), thumb_flexion=_deg(4, 4, 4),
                           translation=(0.0, 0.0, 3.0)),
    "thumb_out": Hand3DPose(thumb_abduction=math.radians(-15)),
    "index_middle_spread": Hand3DPose(abduction=_deg(-10, 5, 4, 6)),
    "index_bent": Hand3DPose(flexion=(_deg(0, 10, 15), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3),
                             translation=(0.0, 0.0, 3.0)),
    "middle_ring_bent": Hand3DPose(flexion=((0.0,) * 3, _deg(5, 8, 8), _deg(5, 8, 8), (0.0,) * 3),
                                   translation=(0.0, 0.0, 5.0)),
    "little_bent": Hand3DPose(flexion=((0.0,) * 3, (0.0,) * 3, (0.0,) * 3, _deg(8, 10, 10)),
                              translation=(0.0, 0.0, 5.0)),
    "tilted": Hand3DPose(abduction=_deg(-4, -1, 2, 5), rotation=(0.05, -0.04, 0.08),
                         translation=(4.0, -3.0, 0.0)),
}


def check_pose(pose, name: str = "pose") -> Hand3DPose:
    """`pose` as a `Hand3DPose` of float JAX arrays; ValueError naming the field if wrong."""
    if not isinstance(pose, Hand3DPose):
        raise ValueError(f"{name}: expected a Hand3DPose, got {type(pose).__name__}")
    out = {}
    for field, shape in _POSE_SHAPES.items():
        value = as_float_array(getattr(pose, field), f"{name}.{field}")
        if tuple(value.shape) != shape:
            raise ValueError(f"{name}.{field}: expected shape {shape}, got {tuple(value.shape)}")
        check_finite(value, f"{name}.{field}")
        out[field] = value.astype(jnp.float32)
    return Hand3DPose(**out)


def hand3d_placement(shape=DEFAULT_SHAPE) -> tuple[float, tuple[float, float, float]]:
    """Scale and centre placing the hand in a volume of array shape `(Z, Y, X)`.

    `scale = min(X / 256, Y / 256, Z / 48)` (the hand shrinks with the volume), `centre` the
    volume's centre `((X-1)/2, (Y-1)/2, (Z-1)/2)` in voxel coordinates.
    """
    shape = _check_shape(shape)
    z, y, x = shape
    scale = min(x / 256.0, y / 256.0, z / 48.0)
    return scale, ((x - 1) / 2.0, (y - 1) / 2.0, (z - 1) / 2.0)


def _check_shape(shape) -> tuple[int, int, int]:
    try:
        out = tuple(int(s) for s in shape)
    except (TypeError, ValueError):
        raise ValueError(f"shape: expected (Z, Y, X) integers, got {shape!r}") from None
    if len(out) != 3 or out[0] < 8 or out[1] < 32 or out[2] < 32:
        raise ValueError(f"shape: expected (Z, Y, X) with Z >= 8 and Y, X >= 32, got {shape!r}")
    return out


def _check_placement(scale, centre):
    scale = check_positive_float(scale, "scale")
    c = np.asarray(centre, dtype=np.float64)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"centre: expected 3 finite coordinates, got {np.asarray(centre)!r}")
    return scale, jnp.asarray(c, dtype=jnp.float32)


_DEFAULT_SCALE, _DEFAULT_CENTRE = 1.0, (127.5, 127.5, 23.5)


# ---------------------------------------------------------------- kinematics (pure JAX)
def _rot_z(a):
    c, s = jnp.cos(a), jnp.sin(a)
    zero, one = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.stack([jnp.stack([c, -s, zero]), jnp.stack([s, c, zero]),
                      jnp.stack([zero, zero, one])])


def _rot_axis(axis, angle):
    """Rodrigues' rotation about a unit `axis` (a constant) by `angle`."""
    k = jnp.asarray([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                     [-axis[1], axis[0], 0.0]], dtype=jnp.float32)
    return jnp.eye(3) + jnp.sin(angle) * k + (1.0 - jnp.cos(angle)) * (k @ k)


def _rot_vector(v):
    """Rotation matrix of a rotation vector; safe (identity) at zero."""
    theta2 = jnp.sum(v * v)
    theta = jnp.sqrt(jnp.where(theta2 > 0, theta2, 1.0))
    k = jnp.stack([jnp.stack([0.0 * v[0], -v[2], v[1]]), jnp.stack([v[2], 0.0 * v[0], -v[0]]),
                   jnp.stack([-v[1], v[0], 0.0 * v[0]])])
    small = theta2 < 1e-12
    a = jnp.where(small, 1.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5, (1.0 - jnp.cos(theta)) / (theta * theta))
    return jnp.eye(3) + a * k + b * (k @ k)


def _direction(fan):
    return np.array([math.sin(fan), -math.cos(fan), 0.0])


def _lateral(fan):
    return np.array([math.cos(fan), math.sin(fan), 0.0])


def _digit_chains():
    """Rest joints of every digit: `(base, direction, lateral, lengths, radii)`, 5 digits."""
    chains = []
    for f in range(4):
        chains.append((np.array(KNUCKLES[f]), _direction(FINGER_FAN[f]), _lateral(FINGER_FAN[f]),
                       FINGER_LENGTHS[f], FINGER_RADII[f]))
    chains.append((np.array(THUMB_BASE), _direction(THUMB_FAN), _lateral(THUMB_FAN),
                   THUMB_LENGTHS, THUMB_RADII))
    return chains


def rest_segments() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-pose capsules in the hand frame: `(a (15,3), b (15,3), radius (15,))`, parts 1-15."""
    a, b, r = [], [], []
    for base, d, _, lengths, radii in _digit_chains():
        joint = base.copy()
        for length, radius in zip(lengths, radii):
            a.append(joint)
            joint = joint + length * d
            b.append(joint)
            r.append(radius)
    return np.array(a), np.array(b), np.array(r)


def _part_transforms_hand(pose: Hand3DPose):
    """`(R (16,3,3), t (16,3))` in the hand frame: posed = R @ rest + t."""
    g_r = _rot_vector(pose.rotation)
    g_t = pose.translation
    rs, ts = [jnp.eye(3)], [jnp.zeros(3)]
    for f, (base, d, lat, lengths, _) in enumerate(_digit_chains()):
        if f < 4:
            abd, flex = pose.abduction[f], pose.flexion[f]
        else:
            abd, flex = pose.thumb_abduction, pose.thumb_flexion
        rot = _rot_z(abd)
        joint_rest = jnp.asarray(base, dtype=jnp.float32)
        joint_posed = joint_rest
        for s in range(3):
            rot = rot @ _rot_axis(lat, flex[s])
            rs.append(rot)
            ts.append(joint_posed - rot @ joint_rest)
            step = jnp.asarray(lengths[s] * d, dtype=jnp.float32)
            joint_posed = joint_posed + rot @ step
            joint_rest = joint_rest + step
    r = jnp.stack(rs)
    t = jnp.stack(ts)
    return jnp.einsum("ij,pjk->pik", g_r, r), t @ g_r.T + g_t


_part_transforms_jit = jax.jit(_part_transforms_hand)


def hand3d_part_transforms(
    pose: Hand3DPose, *, scale: float = _DEFAULT_SCALE, centre=_DEFAULT_CENTRE
) -> tuple[Float[Array, "16 3 3"], Float[Array, "16 3"]]:
    """The rigid transform of every part relative to the rest pose (forward kinematics).

    Each digit is a chain: the proximal segment turns about its base by the abduction (about
    `z`) then the first flexion (about the digit's rest lateral axis); each further segment
    adds its flexion about the same (moving) lateral axis at its proximal joint; then the
    global rotation and translation move everything.

    **Arguments:**
    - `pose`: a `Hand3DPose`.
    - `scale`, `centre`: the placement (default: the 256x256x48 volume).

    **Returns:** `(R, t)`, `(16, 3, 3)` and `(16, 3)`: a rest-pose world point `p` of part `k`
    lies at `R[k] @ p + t[k]` in `pose` (parts numbered as in the module docstring).
    """
    pose = check_pose(pose)
    scale, c = _check_placement(scale, centre)
    r, t = _part_transforms_jit(pose)
    return r, scale * t + c - r @ c


# ---------------------------------------------------------------- signed distance (pure JAX)
def _norm(v):
    """Euclidean norm over the last axis with a finite gradient at zero."""
    return jnp.sqrt(jnp.maximum(jnp.sum(v * v, axis=-1), 1e-20))


def _capsule_sdf(p, a, b, r):
    """Exact signed distance of capsules `(C,)` at points `(..., 3)` -> `(..., C)`."""
    ab = b - a
    ap = p[..., None, :] - a
    t = jnp.clip(jnp.sum(ap * ab, -1) / jnp.sum(ab * ab, -1), 0.0, 1.0)
    return _norm(ap - t[..., None] * ab) - r


def _palm_sdf(q):
    """Exact signed distance of the palm at rest-frame points `(..., 3)`."""
    c = jnp.asarray(PALM_CENTRE, dtype=jnp.float32)
    d = jnp.abs(q[..., :2] - c[:2]) - (jnp.asarray(PALM_CORE, dtype=jnp.float32) - PALM_CORNER)
    outside = _norm(jnp.maximum(d, 0.0))
    inside = jnp.minimum(jnp.max(d, axis=-1), 0.0)
    planar = jnp.maximum(outside + inside - PALM_CORNER, 0.0)  # distance to the core in-plane
    return _norm(jnp.stack([planar, q[..., 2] - c[2]], axis=-1)) - PALM_RADIUS


def _posed_capsules(r, t):
    a, b, rad = rest_segments()
    a = jnp.einsum("pij,pj->pi", r[1:], jnp.asarray(a, jnp.float32)) + t[1:]
    b = jnp.einsum("pij,pj->pi", r[1:], jnp.asarray(b, jnp.float32)) + t[1:]
    return a, b, jnp.asarray(rad, jnp.float32)


def _primitives(pose: Hand3DPose):
    """The posed primitives: palm transform and capsules (computed once per pose)."""
    r, t = _part_transforms_hand(pose)
    return (r[0], t[0]) + _posed_capsules(r, t)


def _part_sdf_prims(prims, q):
    palm_r, palm_t, a, b, rad = prims
    palm = _palm_sdf((q - palm_t) @ palm_r)
    return jnp.concatenate([palm[..., None], _capsule_sdf(q, a, b, rad)], axis=-1)


def part_sdf(pose: Hand3DPose, points, scale, centre):
    """Per-part signed distances `(..., 16)` at world points (internal, not validated)."""
    return scale * _part_sdf_prims(_primitives(pose), (points - centre) / scale)


def _hand_sdf(pose, points, scale, centre):
    return jnp.min(part_sdf(pose, points, scale, centre), axis=-1)


_hand_sdf_jit = jax.jit(_hand_sdf)


def hand3d_sdf(
    pose: Hand3DPose, points: ArrayIn, *, scale: float = _DEFAULT_SCALE, centre=_DEFAULT_CENTRE
) -> Float[Array, "*batch"]:
    """Signed distance (mm, negative inside) to the surface of the hand in `pose`.

    The minimum over the parts' exact distances (capsules; the palm, a ball-swept planar
    rounded rectangle): exact outside the hand and inside any single part, an upper bound on
    the depth where parts overlap. Pure JAX: jit-able and vmap-able in `pose` and `points`.

    **Arguments:**
    - `pose`: a `Hand3DPose`.
    - `points`: `(..., 3)` world points (volume voxel coordinates, mm at the 1 mm grid).
    - `scale`, `centre`: the placement (default: the 256x256x48 volume).

    **Returns:** `(...)` signed distances in world units.
    """
    pose = check_pose(pose)
    p = as_float_array(points, "points")
    if p.ndim < 1 or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (..., 3), got {tuple(p.shape)}")
    check_finite(p, "points")
    scale, c = _check_placement(scale, centre)
    return _hand_sdf_jit(pose, p.astype(jnp.float32), scale, c)


def hand3d_transfer(
    points: ArrayIn, from_pose: Checked, to_pose: Checked, *,
    scale: float = _DEFAULT_SCALE, centre=_DEFAULT_CENTRE,
) -> Float[Array, "N 3"]:
    """Where points on (or near) the hand in `from_pose` go when the hand moves to `to_pose`:
    each point is carried rigidly by the part nearest to it (the smallest per-part signed
    distance). This is how the generator plays the human who finds, in a new scan, the
    feature a vertex marked in an earlier one (§6.2.7), and how the consistency of fitted
    correspondences across scans is measured.

    **Arguments:**
    - `points`: `(N, 3)` world points.
    - `from_pose`, `to_pose`: `Hand3DPose`s.
    - `scale`, `centre`: the placement (default: the 256x256x48 volume).

    **Returns:** `(N, 3)` world points.
    """
    p = as_float_array(points, "points")
    if p.ndim != 2 or p.shape[-1] != 3:
        raise ValueError(f"points: expected shape (N, 3), got {tuple(p.shape)}")
    check_finite(p, "points")
    src, dst = check_pose(from_pose, "from_pose"), check_pose(to_pose, "to_pose")
    scale, c = _check_placement(scale, centre)
    part = jnp.argmin(part_sdf(src, p, scale, jnp.asarray(c, jnp.float32)), axis=-1)
    r0, t0 = hand3d_part_transforms(src, scale=scale, centre=c)
    r1, t1 = hand3d_part_transforms(dst, scale=scale, centre=c)
    rest = jnp.einsum("nji,nj->ni", r0[part], p - t0[part])
    return jnp.einsum("nij,nj->ni", r1[part], rest) + t1[part]


# ---------------------------------------------------------------- volumes
class Hand3DVolume(NamedTuple):
    """One synthetic MR scan of the hand (Heap 1998, §6.2.1).

    **Fields:**
    - `raw`: `(n_slices, Y, X)` uint8, thick slices: slice `j` is centred at
      `z = j * slice_spacing` (1 mm grid coordinates) and averages the object over
      `[z - slice_spacing/2, z + slice_spacing/2]`; `n_slices = round(Z / slice_spacing)`.
    - `pose`: the `Hand3DPose`.
    - `slice_spacing`: mm between slices.
    - `shape`: `(Z, Y, X)` of the 1 mm volume the scan is resampled to.
    - `scale`, `centre`: the placement (for `hand3d_sdf(..., scale=, centre=)`).
    """

    raw: np.ndarray
    pose: Hand3DPose
    slice_spacing: float
    shape: tuple
    scale: float
    centre: tuple


def _bones(r, t):
    """Bone capsules (darker cores, §6.2.1): finger and thumb bones, palm metacarpals."""
    a, b, rad = _posed_capsules(r, t)
    ab = b - a
    bone_a, bone_b, bone_r = a + 0.1 * ab, b - 0.12 * ab, 0.42 * rad
    meta_a = np.array([[k[0] * 0.75, PALM_CENTRE[1] + 30.0, 0.0] for k in KNUCKLES])
    meta_b = np.array([[k[0], k[1] + 4.0, 0.0] for k in KNUCKLES])
    meta_a = jnp.asarray(meta_a, jnp.float32) @ r[0].T + t[0]
    meta_b = jnp.asarray(meta_b, jnp.float32) @ r[0].T + t[0]
    return (jnp.concatenate([bone_a, meta_a]), jnp.concatenate([bone_b, meta_b]),
            jnp.concatenate([bone_r, jnp.full((4,), 4.5, jnp.float32)]))


def thick_slices(values_fn, sdf_fn, outside, n_slices: int, slice_spacing: float, y: int,
                 x: int, tile: int = 16):
    """Thick-slice averages of `values_fn(points (T, T, 3)) -> (T, T)` (internal).

    Each slice averages `n_sub = ceil(slice_spacing)` planes at the centres of equal
    sub-slabs; with occupancies ramped over one sub-slab's width this is the exact average
    over the slab of a half-space bounded by a plane of constant `z`. Tiles of `tile x tile`
    points whose centre lies further than the tile's half-diagonal plus a ramp width from the
    object (`sdf_fn`) are filled with `outside` without evaluating `values_fn`.

    **Returns:** `(n_slices, y, x)` averages.
    """
    n_sub = max(1, math.ceil(slice_spacing - 1e-6))
    width = slice_spacing / n_sub
    offsets = (jnp.arange(n_sub, dtype=jnp.float32) + 0.5) / n_sub - 0.5
    zs = jnp.arange(n_slices, dtype=jnp.float32)[:, None] * slice_spacing + offsets * slice_spacing
    ty, tx = -(-y // tile), -(-x // tile)
    gy, gx = jnp.meshgrid(jnp.arange(ty * tile, dtype=jnp.float32),
                          jnp.arange(tx * tile, dtype=jnp.float32), indexing="ij")
    gx = gx.reshape(ty, tile, tx, tile).transpose(0, 2, 1, 3).reshape(ty * tx, tile, tile)
    gy = gy.reshape(ty, tile, tx, tile).transpose(0, 2, 1, 3).reshape(ty * tx, tile, tile)
    reach = (tile - 1) / math.sqrt(2.0) + width

    def plane(z):
        def chunk(xy):
            cx, cy = xy
            pts = jnp.stack([cx, cy, jnp.full_like(cx, z)], axis=-1)
            far = sdf_fn(jnp.mean(pts, axis=(0, 1))) > reach
            return jax.lax.cond(far, lambda p: jnp.full(p.shape[:2], outside, jnp.float32),
                                values_fn, pts)

        out = jax.lax.map(chunk, (gx, gy)).reshape(ty, tx, tile, tile)
        return out.transpose(0, 2, 1, 3).reshape(ty * tile, tx * tile)[:y, :x]

    planes = jax.lax.map(plane, zs.reshape(-1))
    return planes.reshape(n_slices, n_sub, y, x).mean(axis=1)


def _ramp(sdf, width):
    return jnp.clip(0.5 - sdf / width, 0.0, 1.0)


def _texture_params(key, n: int = 8):
    k1, k2, k3 = jax.random.split(key, 3)
    direction = jax.random.normal(k1, (n, 3))
    direction = direction / jnp.linalg.norm(direction, axis=-1, keepdims=True)
    wavelength = jax.random.uniform(k2, (n,), minval=15.0, maxval=40.0)
    phase = jax.random.uniform(k3, (n,), minval=0.0, maxval=2 * math.pi)
    return direction * (2 * math.pi / wavelength)[:, None], phase


def _render_raw(key, pose, scale, centre, n_slices, slice_spacing, y, x, noise, speckle, texture,
                background, tissue, bone):
    k_tex, k_noise, k_speck = jax.random.split(key, 3)
    r, t = _part_transforms_hand(pose)
    prims = _primitives(pose)
    ba, bb, br = _bones(r, t)
    freq, phase = _texture_params(k_tex)
    width = slice_spacing / max(1, math.ceil(slice_spacing - 1e-6))

    def sdf_fn(pts):
        return scale * jnp.min(_part_sdf_prims(prims, (pts - centre) / scale), axis=-1)

    def intensity(pts):
        q = (pts - centre) / scale
        sdf = scale * jnp.min(_part_sdf_prims(prims, q), axis=-1)
        bone_sdf = scale * jnp.min(_capsule_sdf(q, ba, bb, br), axis=-1)
        tex = jnp.sum(jnp.cos(q @ freq.T + phase), axis=-1) * (texture / 2.0)
        flesh = tissue + tex
        occ, bocc = _ramp(sdf, width), _ramp(bone_sdf, width)
        return background + occ * (flesh - background) - bocc * (flesh - bone)

    signal = thick_slices(intensity, sdf_fn, background, n_slices, slice_spacing, y, x)
    n1, n2 = jax.random.normal(k_noise, (2,) + signal.shape)
    value = jnp.sqrt((signal + noise * n1) ** 2 + (noise * n2) ** 2)  # Rician magnitude
    u = jax.random.uniform(k_speck, signal.shape)
    value = jnp.where(u < 0.5 * speckle, 0.0, jnp.where(u < speckle, 255.0, value))
    return jnp.clip(jnp.round(value), 0, 255).astype(jnp.uint8)


_render_raw_jit = jax.jit(_render_raw, static_argnums=(4, 5, 6, 7))


def hand3d_volume(
    key,
    pose: Hand3DPose,
    *,
    shape=DEFAULT_SHAPE,
    slice_spacing: float = 2.4,
    noise: float = 15.0,
    speckle: float = 0.002,
    texture: float = 8.0,
    background: float = 20.0,
    tissue: float = 200.0,
    bone: float = 130.0,
) -> Hand3DVolume:
    """A synthetic MR scan of the hand in `pose` (Heap 1998, §6.2.1, Fig. 6.1).

    The object is sampled on sub-slice planes, anti-aliased by ramping the occupancy over
    one sub-slab's width of the signed distance, and averaged into thick slices (partial
    volume). Tissue is bright (`tissue` plus a smooth random texture of sd `texture`), the
    bone cores darker (`bone`), the background dark; Rician noise (the magnitude of the signal
    plus complex Gaussian noise of sd `noise`) and salt-and-pepper speckle (a fraction
    `speckle` of voxels set to 0 or 255) make the median filter of §6.2.1 necessary.

    **Arguments:**
    - `key`: a `jax.random` key: the texture, the noise and the speckle (same key, same
      scan).
    - `pose`: a `Hand3DPose`.
    - `shape`: `(Z, Y, X)` of the 1 mm volume (default `(48, 256, 256)`); the hand is placed
      by `hand3d_placement(shape)` (scaled down with smaller volumes).
    - `slice_spacing`: mm between the scan's slices (2.4 in the thesis).
    - `noise`, `speckle`, `texture`, `background`, `tissue`, `bone`: grey levels and noise.

    **Returns:** a `Hand3DVolume`; `raw` has `round(Z / slice_spacing)` slices (20 by default).
    """
    key = check_key(key)
    pose = check_pose(pose)
    shape = _check_shape(shape)
    s = check_positive_float(slice_spacing, "slice_spacing")
    n_slices = int(round(shape[0] / s))
    if n_slices < 2:
        raise ValueError(f"slice_spacing: expected at least 2 slices in Z={shape[0]}, got {s}")
    levels = {name: check_positive_float(v, name, allow_zero=True) for name, v in
              (("noise", noise), ("texture", texture), ("background", background),
               ("tissue", tissue), ("bone", bone))}
    speckle = check_positive_float(speckle, "speckle", allow_zero=True)
    if speckle > 1:
        raise ValueError(f"speckle: expected a fraction in [0, 1], got {speckle}")
    scale, centre = hand3d_placement(shape)
    raw = _render_raw_jit(key, pose, scale, jnp.asarray(centre, jnp.float32), n_slices, s,
                          shape[1], shape[2], levels["noise"], speckle, levels["texture"],
                          levels["background"], levels["tissue"], levels["bone"])
    return Hand3DVolume(np.asarray(raw), pose, s, shape, scale, centre)


def hand3d_set(key, poses=None, *, shape=DEFAULT_SHAPE, **kwargs) -> list[Hand3DVolume]:
    """One scan per pose (default: every `HAND3D_POSES` entry, in order), the keys split
    from `key`.

    **Arguments:**
    - `key`: a `jax.random` key.
    - `poses`: a sequence of `Hand3DPose`s or a dict of them (default `HAND3D_POSES`).
    - `shape`, `**kwargs`: passed to `hand3d_volume`.

    **Returns:** a list of `Hand3DVolume`s.
    """
    key = check_key(key)
    poses = HAND3D_POSES if poses is None else poses
    poses = list(poses.values()) if isinstance(poses, dict) else list(poses)
    keys = jax.random.split(key, len(poses))
    return [hand3d_volume(k, p, shape=shape, **kwargs) for k, p in zip(keys, poses)]
