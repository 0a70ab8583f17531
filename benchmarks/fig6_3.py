"""Fig 6.3-6.5: guided simplex-mesh fitting to voxel hands, and the 3D PDM it gives
(Heap 1998, §6.2.5-6.2.7, §3.6).

Eight synthetic MR scans of the articulated hand (`jaxshape.data.hand3d_volume`: 2.4 mm
slices, Rician noise, speckle, darker bone cores) are pre-processed as §6.2.1 says
(re-sampled to 1 mm in z, 3D median filter, Otsu threshold). The 500-vertex template mesh is
fitted to the first scan from random vertex positions with ~80 guides (stages of 200 / 200 /
60 iterations: guides only, then image forces, then guides removed), and every later scan
from the previous fit, keeping its shape in stage 1, with ~25 guides (50 / 50 / 25). The
generator plays the human who places the guides, and gives the truth: the signed distance
of every fitted vertex to the true surface, and where each vertex should be, so
correspondence drift is measured too. For later scans the "human" places each guide where
the first fit's vertex lies on the new hand.

From the eight fits: a 3D PDM (generalised Procrustes in 3D, PCA) and a 3D hybrid PDM whose
finger and thumb vertices are cylindrical about their knuckles (§3.6, Fig 3.13). Reported:
per scan, the residual distance to the true surface after every stage, the iterations to
converge, the guides used, and correspondence: how far each vertex of a later fit is from
where the first fit's vertex lies on this hand (`hand3d_transfer`: carried by its part);
the modes' variance; where each mode moves the hand (share of
motion on the digits); and the two models' compactness. The outcome lines judge the thesis's
claims: a fit converges when its mean distance to the true surface ends under one voxel
(1 mm) with its residual settled before its iterations end, and a mode shows finger and
thumb motion when the digits carry more of its motion than their share of the vertices.

    .venv/bin/python benchmarks/fig6_3.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import time

import _claims
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from _common import machine, parser, table, write_json

from jaxshape.data import (
    HAND3D_POSES,
    Hand3DPose,
    hand3d_guides,
    hand3d_placement,
    hand3d_sdf,
    hand3d_template,
    hand3d_transfer,
    hand3d_vertices,
    hand3d_volume,
)
from jaxshape.data._hand3d import check_pose
from jaxshape.image import preprocess_volume
from jaxshape.mesh import FitOptions, Guides, fit_simplex_mesh
from jaxshape.models import PDM, HybridMapping, HybridPDM


class TrueSurface(eqx.Module):
    """The true surface's signed distance as a pytree: the pose is traced, so every scan
    reuses the compiled fitting stages (a fresh closure per scan would recompile them)."""

    pose: Hand3DPose
    scale: float = eqx.field(static=True)
    centre: tuple = eqx.field(static=True)

    def __call__(self, points):
        return hand3d_sdf(self.pose, points, scale=self.scale, centre=self.centre)


#: Convergence: the first iteration after which the residual stays within this of its final.
CONVERGED_MM = 0.1


def converged_at(residual: np.ndarray, tol: float = CONVERGED_MM) -> int:
    """The first iteration from which the residual stays within `tol` of its final value."""
    off = np.abs(residual - residual[-1]) > tol
    return int(np.max(np.nonzero(off)[0]) + 1) if off.any() else 0


def fit_scans(key, template, volumes, placement, *, n_first, n_later, first_iters, later_iters,
              spread):
    """Fit the template to every scan in turn; returns the fits and a record per scan."""
    scale, centre = placement
    c = jnp.asarray(centre, jnp.float32)
    v = template.rest_points.shape[0]
    options = FitOptions()
    fits, records = [], []
    previous = None
    for k, vol in enumerate(volumes):
        t0 = time.perf_counter()
        binary = preprocess_volume(vol.raw, vol.slice_spacing)
        t_pre = time.perf_counter() - t0
        first = previous is None
        if first:
            initial = c + spread * scale * jax.random.normal(key, (v, 3))
        else:
            initial = previous
        n_guides = n_first if first else n_later
        index, target = hand3d_guides(template, vol.pose, n_guides, scale=scale, centre=centre)
        if not first:
            # The human finds, in the new scan, the feature each guided vertex marked on the
            # first fit (not the template's idea of it): carry the first fit's vertex there.
            target = hand3d_transfer(fits[0][index], volumes[0].pose, vol.pose, scale=scale,
                                     centre=centre)

        truth = TrueSurface(check_pose(vol.pose), scale, tuple(centre))
        t0 = time.perf_counter()
        result = fit_simplex_mesh(binary, template.topology, initial,
                                  guides=Guides(index, target),
                                  iterations=first_iters if first else later_iters,
                                  keep_shape=not first, options=options, truth_sdf=truth)
        points = jax.block_until_ready(result.points)
        t_fit = time.perf_counter() - t0
        residual = np.asarray(result.residual)
        stages = np.cumsum(result.stage_iterations)
        at_stage = [float(residual[s - 1]) for s in stages]
        # Correspondence: scan 0 against the template's placement of each vertex (how far the
        # fit from a random start lands from where the guides' author drew it); later scans
        # against where the first fit's vertex should be on this hand.
        if first:
            expected = hand3d_vertices(template, vol.pose, scale=scale, centre=centre)
        else:
            expected = hand3d_transfer(fits[0], volumes[0].pose, vol.pose, scale=scale,
                                       centre=centre)
        drift = np.linalg.norm(np.asarray(points) - np.asarray(expected), axis=1)
        final = np.abs(np.asarray(truth(points)))
        records.append({
            "scan": k, "start": "random" if first else "previous fit", "guides": n_guides,
            "iterations": int(stages[-1]), "stage_iterations": list(result.stage_iterations),
            "converged_at": converged_at(residual),
            "initial_residual_mm": float(residual[0]),
            "residual_after_stage_mm": at_stage,
            "final_mean_mm": float(final.mean()), "final_p95_mm": float(np.percentile(final, 95)),
            "final_max_mm": float(final.max()),
            "correspondence_median_mm": float(np.median(drift)),
            "correspondence_p95_mm": float(np.percentile(drift, 95)),
            "preprocess_s": t_pre, "fit_s": t_fit, "residual_curve": residual.tolist(),
        })
        fits.append(points)
        previous = points
    return jnp.stack(fits), records


def digit_share(mode: np.ndarray, part: np.ndarray) -> float:
    """The share of a mode's squared motion carried by finger and thumb vertices."""
    m = np.sum(mode.reshape(-1, 3) ** 2, axis=1)
    return float(m[part > 0].sum() / m.sum())


def knuckle_mapping(template, fits) -> HybridMapping:
    """Fig 3.13's hybrid: each digit's vertices cylindrical about the vertex nearest its
    knuckle, in the frame of two palm vertices (the plane of the palm), so a finger's
    in-plane swing is one angle; the palm stays Cartesian."""
    part = np.asarray(template.part)
    mean = np.asarray(fits).mean(axis=0)
    palm = np.nonzero(part == 0)[0]
    palm_centre = mean[palm].mean(axis=0)
    polar = {}
    for digit in range(5):
        members = np.nonzero((part >= 1 + 3 * digit) & (part < 4 + 3 * digit))[0]
        if members.size == 0:
            continue
        base = members[part[members] == 1 + 3 * digit]
        tip_dir = mean[members].mean(axis=0) - palm_centre
        # The knuckle: the palm vertex nearest the digit's proximal vertices.
        prox = mean[base].mean(axis=0) if base.size else mean[members].mean(axis=0)
        c = int(palm[np.argmin(np.linalg.norm(mean[palm] - prox, axis=1))])
        # Axis: toward the far end of the palm; secondary: across the palm.
        a = int(palm[np.argmax((mean[palm] - mean[c]) @ -tip_dir)])
        side = np.cross(tip_dir, [0.0, 0.0, 1.0])
        b = int(palm[np.argmax((mean[palm] - mean[c]) @ side)])
        for p in members.tolist():
            polar[p] = ("cylindrical", c, a, b)
    return HybridMapping.create(len(part), polar, dim=3)


#: A fit has converged onto the surface when its mean distance to it is under one voxel (mm).
ON_SURFACE_MM = 1.0


def _settled(r: dict) -> bool:
    return r["final_mean_mm"] < ON_SURFACE_MM and r["converged_at"] < r["iterations"]


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of Figs 6.3-6.5 from the per-scan records (`results["scans"]`, as
    `fit_scans` gives them, the first from a random start) and the 3D PDM's modes
    (`results["pdm"]`: `digit_share` per mode, `digit_vertex_share`). A fit converges when
    its mean distance to the true surface ends under one voxel (1 mm) and its residual has
    settled (`converged_at`) before its iterations end. A --quick run fits a coarser mesh
    to three half-resolution scans: it tests none of them."""
    first, later = results["scans"][0], results["scans"][1:]
    shares = results["pdm"]["digit_share"][:2]
    base = results["pdm"]["digit_vertex_share"]
    out = [_claims.claim(
        "guided simplex-mesh fit converges from a random start (first scan, ~80 guides)",
        "converges", first["final_mean_mm"], held=_settled(first), tested=not quick,
        note=f"mean distance to the true surface (mm) at the end; held under {ON_SURFACE_MM:g} "
             f"mm and settled before the end ({first['converged_at']} of "
             f"{first['iterations']} iterations, {first['guides']} guides)")]
    if later:
        worst = max(later, key=lambda r: r["final_mean_mm"])
        out.append(_claims.claim(
            "later scans' fits converge from the previous fit (~25 guides, fewer iterations)",
            "converges", worst["final_mean_mm"], held=all(_settled(r) for r in later),
            tested=not quick,
            note=f"the largest mean distance to the true surface (mm) of the {len(later)} "
                 f"later scans; held if every one ends under {ON_SURFACE_MM:g} mm, settled "
                 f"before its {worst['iterations']} iterations end ({worst['guides']} "
                 f"guides)"))
        slowest = max(r["converged_at"] for r in later)
        ratio = slowest / first["converged_at"] if first["converged_at"] else float("nan")
        out.append(_claims.claim(
            "later scans settle in fewer iterations than the first", "fewer iterations",
            ratio, held=slowest < first["converged_at"], tested=not quick,
            note=f"the slowest later scan's iterations to settle / the first's "
                 f"({slowest} / {first['converged_at']})"))
    out.append(_claims.claim(
        "the 3D PDM's first two modes show finger and thumb motion", "finger/thumb motion",
        min(shares), held=all(x > base for x in shares), tested=not quick,
        note=f"the lesser of the first two modes' shares of motion on the digits; held if "
             f"both exceed the digits' share of the vertices ({base:.2f})"))
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--scans", type=int, default=8)
    args = p.parse_args()
    shape = (24, 128, 128) if args.quick else (48, 256, 256)
    frequency = 3 if args.quick else 5
    n_scans = 3 if args.quick else args.scans
    template = hand3d_template(frequency)
    v = int(template.rest_points.shape[0])
    n_first, n_later = max(8, round(80 * v / 500)), max(4, round(25 * v / 500))
    placement = hand3d_placement(shape)
    poses = list(HAND3D_POSES.values())[:n_scans]
    key = jax.random.key(args.seed)
    volumes = [hand3d_volume(jax.random.fold_in(key, k), pose, shape=shape)
               for k, pose in enumerate(poses)]
    first_iters, later_iters = (200, 200, 60), (50, 50, 25)
    fits, records = fit_scans(jax.random.fold_in(key, 99), template, volumes, placement,
                              n_first=n_first, n_later=n_later, first_iters=first_iters,
                              later_iters=later_iters, spread=15.0)

    print(f"Fig 6.3-6.4: fitting {v}-vertex simplex meshes to {n_scans} scans {shape[::-1]} "
          f"(x, y, z), residual = mean |distance to the true surface| (mm)")
    rows = [[r["scan"], r["start"], r["guides"], r["iterations"], r["converged_at"],
             f"{r['initial_residual_mm']:.1f}",
             " / ".join(f"{x:.2f}" for x in r["residual_after_stage_mm"]),
             f"{r['final_p95_mm']:.2f}", f"{r['correspondence_median_mm']:.2f}",
             f"{r['fit_s']:.2f}"] for r in records]
    print(table(rows, ["scan", "start", "guides", "iters", "converged", "initial",
                       "after stages 1/2/3", "p95", "corr. median", "fit s (with compile)"]))

    pdm = PDM.fit(fits, n_modes=min(len(poses) - 1, 7))
    var = np.asarray(pdm.variances)
    part = np.asarray(template.part)
    modes = np.asarray(pdm.modes)
    shares = [digit_share(modes[:, j], part) for j in range(modes.shape[1])]
    print(f"\nFig 6.5: 3D PDM of the {n_scans} fits: mode variances "
          f"{np.round(var, 1).tolist()} (mm², {100 * var[:2].sum() / var.sum():.0f}% in two "
          "modes); share of each mode's motion on the digits "
          f"{np.round(shares, 2).tolist()}")
    hybrid = HybridPDM.fit(fits, knuckle_mapping(template, fits), n_modes=min(len(poses) - 1, 7))
    hv = np.asarray(hybrid.linear.variances)
    print(f"Fig 3.13: hybrid 3D PDM (digits cylindrical about their knuckles): "
          f"{int(np.sum(np.asarray(hybrid.mapping.kind) > 0))} cylindrical vertices; share of "
          f"variance in the first mode {hv[0] / hv.sum():.2f} against the linear PDM's "
          f"{var[0] / var.sum():.2f}")

    pdm_record = {"variances": var.tolist(), "digit_share": shares,
                  "digit_vertex_share": float(np.mean(part > 0))}
    claim_list = _claims.report(claims({"scans": records, "pdm": pdm_record}, args.quick))

    write_json(args.json, {
        "experiment": "fig6_3", "quick": args.quick, "shape_zyx": list(shape),
        "vertices": v, "scans": records, "claims": claim_list,
        "pdm": pdm_record,
        "hybrid": {"variances": hv.tolist(),
                   "cylindrical": int(np.sum(np.asarray(hybrid.mapping.kind) > 0))},
        "settings": {"first_iterations": first_iters, "later_iterations": later_iters,
                     "guides_first": n_first, "guides_later": n_later,
                     "converged_tol_mm": CONVERGED_MM, "random_spread_mm": 15.0,
                     "seed": args.seed},
        "machine": machine(),
    })
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(6, 4))
        for r in records:
            ax.semilogy(r["residual_curve"], label=f"scan {r['scan']} ({r['start']})")
        ax.set_xlabel("iteration")
        ax.set_ylabel("mean |distance to true surface| (mm)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
