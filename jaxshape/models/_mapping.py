"""The Cartesian-polar mapping of the hybrid PDM (Heap 1998, §3.2, §3.5 eq 3.10, §3.6).

Each landmark keeps its Cartesian coordinates or is re-expressed relative to reference
landmarks: polar about a centre `c` with angles from an axis reference `a` (2D), cylindrical
or spherical about `c` in the frame of `a` and a secondary reference `b` (3D, Fig 3.12).
Angles become arc lengths through a constant scale `R_p` (§3.2.1), and each angle is taken in
whichever of the ranges `[-π, π)` and `[0, 2π)` gives it the smaller spread over the training
set (§3.2.2).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_points
from ..geometry import (
    from_cylindrical,
    from_polar,
    from_spherical,
    local_frame_3d,
    to_cylindrical,
    to_polar,
    to_spherical,
    wrap_angle,
)

CARTESIAN, POLAR, CYLINDRICAL, SPHERICAL = 0, 1, 2, 3
KIND_NAMES = {CARTESIAN: "cartesian", POLAR: "polar", CYLINDRICAL: "cylindrical",
              SPHERICAL: "spherical"}
_KINDS_BY_NAME = {v: k for k, v in KIND_NAMES.items()}


def _dependency_levels(n, kind, centre, axis, axis2):
    """Topological levels: landmarks placeable once all earlier levels are (Kahn's sort)."""
    deps = []
    for p in range(n):
        if kind[p] == CARTESIAN:
            deps.append(set())
        elif kind[p] == POLAR:
            deps.append({centre[p], axis[p]})
        else:
            deps.append({centre[p], axis[p], axis2[p]})
    placed: set[int] = set()
    levels = []
    remaining = set(range(n))
    while remaining:
        level = sorted(p for p in remaining if deps[p] <= placed)
        if not level:
            raise ValueError(
                f"mapping: the reference landmarks form a cycle among landmarks "
                f"{sorted(remaining)}; a polar landmark's centre and axis must be placeable first"
            )
        levels.append(tuple(level))
        placed.update(level)
        remaining.difference_update(level)
    return tuple(levels)


class HybridMapping(eqx.Module):
    """Which landmarks are Cartesian and which polar, and about what (Heap 1998, §3.2).

    Build one with `HybridMapping.create`, by hand or from `models.pivots`; `calibrate` fits
    the arc-length scales and angle ranges to a training set (`HybridPDM.fit` does this).

    **Fields:**
    - `kind`: per landmark, 0 Cartesian, 1 polar (2D), 2 cylindrical, 3 spherical (3D).
    - `centre`, `axis`, `axis2`: per landmark, the centre `c`, primary axis reference `a`
      and (3D) secondary reference `b`; -1 where unused.
    - `levels`: the dependency order, landmarks grouped so each group needs only earlier ones.
    - `dim`: 2 or 3.
    - `radius_scale`: `(N,)` `R_p`, turning the first angle into an arc length (1 where unused).
    - `radius_scale2`: `(N,)` the same for a spherical landmark's elevation.
    - `angle_centre`: `(N,)` 0 (angles in `[-π, π)`) or π (angles in `[0, 2π)`).
    """

    kind: tuple[int, ...] = eqx.field(static=True)
    centre: tuple[int, ...] = eqx.field(static=True)
    axis: tuple[int, ...] = eqx.field(static=True)
    axis2: tuple[int, ...] = eqx.field(static=True)
    levels: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    dim: int = eqx.field(static=True)
    radius_scale: Float[Array, " N"]
    radius_scale2: Float[Array, " N"]
    angle_centre: Float[Array, " N"]

    def __check_init__(self):
        n = len(self.kind)
        for name in ("centre", "axis", "axis2"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"mapping: {name} has {len(getattr(self, name))} entries, "
                                 f"expected one per landmark ({n})")
        if self.radius_scale.shape != (n,) or self.angle_centre.shape != (n,):
            raise ValueError(f"mapping: radius_scale and angle_centre must have shape ({n},)")

    @classmethod
    def create(cls, n_landmarks: int, polar: dict | None = None, dim: int = 2) -> HybridMapping:
        """A mapping from a specification.

        **Arguments:**
        - `n_landmarks`: `N`.
        - `polar`: `{p: (c, a)}` in 2D (landmark `p` polar about centre `c`, angles from the
          direction of `a`); in 3D `{p: ("cylindrical" | "spherical", c, a, b)}`. Landmarks
          not named are Cartesian.
        - `dim`: 2 or 3.

        Raises `ValueError` for an index out of range, a landmark that refers to itself, a
        repeated reference, or references that form a cycle.
        """
        if dim not in (2, 3):
            raise ValueError(f"dim: expected 2 or 3, got {dim!r}")
        if isinstance(n_landmarks, bool) or not isinstance(n_landmarks, (int, np.integer)) \
                or n_landmarks < 1:
            raise ValueError(f"n_landmarks: expected a positive integer, got {n_landmarks!r}")
        n = int(n_landmarks)
        kind, centre, axis, axis2 = [CARTESIAN] * n, [-1] * n, [-1] * n, [-1] * n
        for p, spec in (polar or {}).items():
            if not isinstance(p, (int, np.integer)) or not 0 <= p < n:
                raise ValueError(f"polar: landmark {p!r} is out of range [0, {n})")
            spec = tuple(spec)
            if dim == 2:
                if len(spec) != 2:
                    raise ValueError(f"polar: landmark {p}: expected (centre, axis), got {spec!r}")
                k, refs = POLAR, spec
            else:
                if len(spec) != 4 or spec[0] not in ("cylindrical", "spherical"):
                    raise ValueError(
                        f"polar: landmark {p}: expected ('cylindrical' | 'spherical', centre, "
                        f"axis, axis2), got {spec!r}"
                    )
                k, refs = _KINDS_BY_NAME[spec[0]], spec[1:]
            for r in refs:
                if not isinstance(r, (int, np.integer)) or not 0 <= r < n:
                    raise ValueError(f"polar: landmark {p}: reference {r!r} is out of range "
                                     f"[0, {n})")
            if p in refs:
                raise ValueError(f"polar: landmark {p} refers to itself ({spec!r})")
            if len(set(refs)) != len(refs):
                raise ValueError(f"polar: landmark {p}: centre and axis references must differ, "
                                 f"got {spec!r}")
            kind[p] = k
            centre[p], axis[p] = int(refs[0]), int(refs[1])
            if dim == 3:
                axis2[p] = int(refs[2])
        levels = _dependency_levels(n, kind, centre, axis, axis2)
        return cls(tuple(kind), tuple(centre), tuple(axis), tuple(axis2), levels, dim,
                   jnp.ones(n), jnp.ones(n), jnp.zeros(n))

    @property
    def n_landmarks(self) -> int:
        return len(self.kind)

    @property
    def polar_landmarks(self) -> tuple[int, ...]:
        return tuple(p for p, k in enumerate(self.kind) if k != CARTESIAN)

    def spec(self) -> dict:
        """The `polar` dictionary `create` takes."""
        out = {}
        for p in self.polar_landmarks:
            if self.dim == 2:
                out[p] = (self.centre[p], self.axis[p])
            else:
                out[p] = (KIND_NAMES[self.kind[p]], self.centre[p], self.axis[p], self.axis2[p])
        return out

    # -- the maps --------------------------------------------------------------------------

    def _index(self, refs):
        return jnp.asarray([r if r >= 0 else p for p, r in enumerate(refs)], dtype=jnp.int32)

    def raw_coordinates(self, x: Float[Array, "N d"]) -> Float[Array, "N d"]:
        """Per landmark its Cartesian coordinates or `(r, θ)` / `(ρ, θ, z)` / `(r, θ, φ)`,
        angles in radians wrapped into each landmark's range, before arc-length scaling."""
        kind = np.asarray(self.kind)
        polar = jnp.asarray(kind != CARTESIAN)[:, None]
        c = x[self._index(self.centre)]
        # Cartesian landmarks have no references: give them harmless stand-ins, so neither
        # the values nor the derivatives of the unused polar branch are 0/0 (double `where`)
        rel = jnp.where(polar, x - c, 1.0)
        axis = jnp.where(polar, x[self._index(self.axis)] - c, jnp.eye(self.dim)[0])
        if self.dim == 2:
            pol = to_polar(rel, axis)
            pol = pol.at[:, 1].set(wrap_angle(pol[:, 1], self.angle_centre))
            return jnp.where(polar, pol, x)
        axis2 = jnp.where(polar, x[self._index(self.axis2)] - c, jnp.eye(3)[1])
        frame = local_frame_3d(jnp.zeros_like(axis), axis, axis2)
        cyl = to_cylindrical(rel, frame)
        sph = to_spherical(rel, frame)
        cyl = cyl.at[:, 1].set(wrap_angle(cyl[:, 1], self.angle_centre))
        sph = sph.at[:, 1].set(wrap_angle(sph[:, 1], self.angle_centre))
        out = jnp.where(jnp.asarray(kind == CYLINDRICAL)[:, None], cyl, x)
        return jnp.where(jnp.asarray(kind == SPHERICAL)[:, None], sph, out)

    def _scales(self):
        """Per landmark and coordinate, the factor from raw coordinates to `q`."""
        kind = np.asarray(self.kind)
        ones = jnp.ones(self.n_landmarks)
        polar = jnp.asarray(kind != CARTESIAN)
        col1 = jnp.where(polar, self.radius_scale, ones)
        if self.dim == 2:
            return jnp.stack([ones, col1], axis=-1)
        col2 = jnp.where(jnp.asarray(kind == SPHERICAL), self.radius_scale2, ones)
        return jnp.stack([ones, col1, col2], axis=-1)

    def forward(self, x: Float[Array, "N d"]) -> Float[Array, "N d"]:
        """`q = P(x)`: the hybrid parameters of a shape (Heap 1998, §3.2), angles as arc
        lengths `R_p θ`."""
        return self.raw_coordinates(x) * self._scales()

    def inverse(self, q: Float[Array, "N d"]) -> Float[Array, "N d"]:
        """`x = P⁻¹(q)`: landmarks placed in dependency order (§3.2, "the order in which
        landmarks are mapped is important"); the order is static, each level vectorised."""
        raw = q / self._scales()
        x = jnp.zeros_like(q)
        for level in self.levels:
            idx = np.asarray(level)
            kinds = np.asarray(self.kind)[idx]
            cart = idx[kinds == CARTESIAN]
            if cart.size:
                x = x.at[cart].set(raw[cart])
            for k in (POLAR, CYLINDRICAL, SPHERICAL):
                sel = idx[kinds == k]
                if not sel.size:
                    continue
                c = x[np.asarray(self.centre)[sel]]
                a = x[np.asarray(self.axis)[sel]]
                if k == POLAR:
                    offset = from_polar(raw[sel], a - c)
                else:
                    frame = local_frame_3d(c, a, x[np.asarray(self.axis2)[sel]])
                    offset = (from_cylindrical if k == CYLINDRICAL else from_spherical)(
                        raw[sel], frame)
                x = x.at[sel].set(c + offset)
        return x

    def residual(self, x: Float[Array, "N d"], dx: Float[Array, "N d"], method: str = "exact"):
        """`dq = M(dx, x)`, the hybrid-parameter change of landmark movements `dx` at shape
        `x` (Heap 1998, eq 3.10), for ASM.

        `method="exact"` (default) is the linearisation of `forward` at `x`, `dq = J(x) dx`:
        it also accounts for the movement of each polar landmark's centre and axis
        references. `method="thesis"` is eq 3.10 as printed, each landmark's own movement
        only: `dr = (x dx + y dy)/r`, `dθ = (x dy - y dx)/r²` with `(x, y)` its offset from the
        centre, the angle change scaled by `R_p` to an arc length (the thesis prints `R_p`
        on the radial term, which would not match `q`'s units; we read it as on the angular
        one). The two agree when the references do not move. 2D only for `"thesis"`.
        """
        if method == "exact":
            return jax.jvp(self.forward, (x,), (dx,))[1]
        if method != "thesis":
            raise ValueError(f"method: expected 'exact' or 'thesis', got {method!r}")
        if self.dim != 2:
            raise ValueError("method: 'thesis' is the 2D eq 3.10; use 'exact' in 3D")
        rel = x - x[self._index(self.centre)]
        r2 = jnp.maximum(jnp.sum(rel * rel, axis=-1), 1e-12)
        dr = jnp.sum(rel * dx, axis=-1) / jnp.sqrt(r2)
        dtheta = (rel[:, 0] * dx[:, 1] - rel[:, 1] * dx[:, 0]) / r2
        pol = jnp.stack([dr, self.radius_scale * dtheta], axis=-1)
        return jnp.where(jnp.asarray(np.asarray(self.kind) == POLAR)[:, None], pol, dx)

    # -- fitting to a training set -----------------------------------------------------------

    def calibrate(self, shapes) -> HybridMapping:
        """The mapping with `R_p` and the angle ranges fitted to a training set `(E, N, d)`:
        `R_p` the mean distance of landmark `p` from its centre (for a cylindrical landmark,
        from the axis; a spherical one's elevation uses the same mean distance), and each
        angle in the range, `[-π, π)` or `[0, 2π)`, where its s.d. is smaller (§3.2.1-3.2.2)."""
        shapes = check_points(shapes, "shapes", rank=3, dims=(self.dim,),
                              n_landmarks=self.n_landmarks)
        if shapes.shape[0] < 2:
            raise ValueError(f"shapes: expected at least 2 examples, got {shapes.shape[0]}")
        base = eqx.tree_at(lambda m: (m.radius_scale, m.radius_scale2, m.angle_centre), self,
                           (jnp.ones(self.n_landmarks), jnp.ones(self.n_landmarks),
                            jnp.zeros(self.n_landmarks)))
        raw = np.asarray(jax.vmap(base.raw_coordinates)(shapes), np.float64)
        polar = np.asarray(self.kind) != CARTESIAN
        theta = raw[:, :, 1]
        sd_signed = theta.std(axis=0)
        sd_positive = np.mod(theta, 2 * np.pi).std(axis=0)
        centre = np.where(polar & (sd_positive < sd_signed - 1e-12), np.pi, 0.0)
        radius = np.where(polar, np.maximum(raw[:, :, 0].mean(axis=0), 1e-6), 1.0)
        radius2 = np.where(np.asarray(self.kind) == SPHERICAL, radius, 1.0)
        return eqx.tree_at(lambda m: (m.radius_scale, m.radius_scale2, m.angle_centre), self,
                           (jnp.asarray(radius, jnp.float32), jnp.asarray(radius2, jnp.float32),
                            jnp.asarray(centre, jnp.float32)))
