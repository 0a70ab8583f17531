"""Fig 6.8 and §6.4: tracking the 3D hand PDM from one 2D view (Heap 1998, §6.3-6.4).

Synthetic sequences of the posed 3D PDM's silhouette (scaled orthographic projection,
bright on dark) are tracked by the §6.3 ASM adaptation: boundary vertices by the 30°
normal test, the strongest edge along each projected normal, the weighted least-squares
update of eqs 6.8-6.14 (weighted Arun SVD for the rotation), one iteration per frame. The
scenarios follow the thesis's qualitative evaluation:

- `in-plane`: translation, in-plane rotation and scale ("tracked with no difficulty");
- `out-of-plane`: a roll about the hand's long axis, scale free against scale fixed ("the
  transition ... produced a decrease in scale instead of the expected rotation"; "to
  circumvent this problem, the model size was fixed");
- `deformation`: the first shape mode swinging by 2 s.d. at a fixed pose;
- `occlusion`: the hand turned side-on (pitched 70°), so digits hide one another, with the
  occlusion test of eqs 6.19-6.20 on and off ("occluded vertices tended to be attracted to
  the nearest visible edge").

Each is run with the simple and the directional weights (eqs 6.15-6.18). Reported per run:
mean posed-vertex error in 3D (mm) and in the image (px), rotation error (deg), scale
error, shape error (mm), vertices with evidence, frames per second (warm, this machine).
The outcome lines judge the thesis's claims for the directional weights: a motion is
tracked when the mean projected-vertex error stays under 5 px, a roll is taken for a change
of scale when the free scale's mean error exceeds 10%, and fixing the size or detecting
occlusion helps when it lowers the error.

    .venv/bin/python benchmarks/fig6_8.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import dataclasses

import numpy as np
from _claims import claim, report
from _common import machine, parser, table, write_json
from _hand3d_tracking import bar_plot, errors, frames_of, hand_model, motion, run

from jaxshape.mesh import Track3DOptions, View

SHAPE = (320, 320)


def scenarios(model, n_frames: int) -> dict:
    return {
        "in-plane": motion(n_frames, shift=(25.0, 20.0, 0.0), turn_deg=25.0, scale=0.12,
                           model=model),
        "out-of-plane": motion(n_frames, roll_deg=40.0, model=model),
        "deformation": motion(n_frames, mode_sd=2.0, model=model),
        "occlusion": motion(n_frames, roll_deg=20.0, turn_deg=10.0, model=model,
                            start=np.deg2rad(70.0)),
    }


def settings(name: str) -> list[tuple[str, dict]]:
    if name == "out-of-plane":
        return [("free scale", {}), ("fixed scale", {"fixed_scale": True})]
    if name == "occlusion":
        return [("occlusion on", {"occlusion": True}), ("occlusion off", {"occlusion": False})]
    return [("", {})]


#: A motion is tracked when the mean projected-vertex error stays under this (px): half the
#: reach of the edge search along each normal (21 samples 1 px apart, ±10 px).
TRACKED_PX = 5.0
#: A roll is taken for a change of scale when the mean scale error exceeds this.
SCALE_TAKEN = 0.1


def _run(runs, scenario, setting="", weights="directional"):
    return next(r for r in runs if r["scenario"] == scenario and r["setting"] == setting
                and r["weights"] == weights)


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claims of §6.4 from the tracking runs (`results["runs"]`: one record per
    scenario, setting and weighting, with `errors`' numbers), for the directional weights
    (eqs 6.15-6.18, the thesis's improvement on the simple ones). A --quick run (40 frames:
    the same motions three times as fast per frame, and a coarser mesh) tests none of
    them."""
    runs = results["runs"]
    inplane, deform = _run(runs, "in-plane"), _run(runs, "deformation")
    free, fixed = _run(runs, "out-of-plane", "free scale"), _run(runs, "out-of-plane",
                                                                   "fixed scale")
    on, off = _run(runs, "occlusion", "occlusion on"), _run(runs, "occlusion", "occlusion off")
    rot = fixed["rotation_deg_mean"] / free["rotation_deg_mean"]
    occ = on["vertex_2d_px_mean"] / off["vertex_2d_px_mean"]
    return [
        claim("in-plane translation, rotation and scale tracked", "no difficulty",
              inplane["vertex_2d_px_mean"], held=inplane["vertex_2d_px_mean"] < TRACKED_PX,
              tested=not quick,
              note=f"mean projected-vertex error (px); held under {TRACKED_PX:g} px; rotation "
                   f"error {inplane['rotation_deg_mean']:.1f} deg, scale error "
                   f"{100 * inplane['scale_error_mean']:.1f}%"),
        claim("with free scale an out-of-plane roll is taken for a change of scale",
              "decrease in scale", free["scale_error_mean"],
              held=free["scale_error_mean"] > SCALE_TAKEN, tested=not quick,
              note=f"mean scale error over a 40 deg roll (the true scale is constant); held "
                   f"over {SCALE_TAKEN:g}"),
        claim("out-of-plane roll tracked better with the size fixed", "better", rot,
              held=rot < 1.0, tested=not quick,
              note=f"mean rotation error with the scale fixed / free ("
                   f"{fixed['rotation_deg_mean']:.1f} / {free['rotation_deg_mean']:.1f} deg); "
                   f"held under 1"),
        claim("clearly visible deformations tracked", "tracked well",
              deform["vertex_2d_px_mean"], held=deform["vertex_2d_px_mean"] < TRACKED_PX,
              tested=not quick,
              note=f"a 2 s.d. swing of mode 1: mean projected-vertex error (px); held under "
                   f"{TRACKED_PX:g} px"),
        claim("occlusion detection stops occluded vertices being drawn to visible edges",
              "no longer experienced", occ, held=occ < 1.0, tested=not quick,
              note=f"hand side-on: mean projected-vertex error with occlusion detection / "
                   f"without ({on['vertex_2d_px_mean']:.2f} / {off['vertex_2d_px_mean']:.2f} "
                   f"px); held under 1"),
    ]


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    frequency, n_frames = (3, 40) if args.quick else (5, 120)
    template, model = hand_model(frequency)
    topology = template.topology
    view = View.create(np.eye(3), 1.3, (SHAPE[1] / 2, SHAPE[0] / 2))
    base = Track3DOptions()  # the edge search: _hand3d_tracking.MEASURE
    rows, records = [], []
    for name, truth in scenarios(model, n_frames).items():
        frames = frames_of(model, topology, truth, (view,), SHAPE, seed=args.seed)
        for label, change in settings(name):
            for weighting in ("simple", "directional"):
                opts = dataclasses.replace(base, directional=weighting == "directional",
                                           **change)
                result, fps, compile_s = run(model, topology, frames, truth, (view,), opts)
                e = errors(model, result, truth, view)
                rec = {"scenario": name, "setting": label, "weights": weighting, "fps": fps,
                       "compile_s": compile_s, **e}
                records.append(rec)
                rows.append([name, label, weighting, f"{e['vertex_3d_mean']:.2f}",
                             f"{e['vertex_2d_px_mean']:.2f}", f"{e['rotation_deg_mean']:.1f}",
                             f"{e['rotation_deg_max']:.1f}",
                             f"{100 * e['scale_error_mean']:.1f}", f"{e['shape_mean']:.2f}",
                             f"{e['evidence_vertices_mean']:.0f}", f"{fps:.0f}"])
    v = topology.n_vertices
    print(f"Fig 6.8: {v}-vertex 3D hand PDM ({model.n_params} modes) tracked from one view, "
          f"{n_frames} frames {SHAPE[1]}x{SHAPE[0]}, one iteration per frame")
    print(table(rows, ["scenario", "setting", "weights", "3D err", "2D err px", "rot deg",
                       "rot max", "scale err %", "shape err", "evidence", "fps"]))
    claim_list = report(claims({"runs": records}, args.quick))
    write_json(args.json, {"experiment": "fig6_8", "quick": args.quick, "vertices": v,
                           "frames": n_frames, "image_shape": list(SHAPE), "runs": records,
                           "claims": claim_list, "machine": machine()})
    if args.plot:
        bar_plot(args.plot, [f"{r['scenario']}\n{r['setting']}\n{r['weights']}" for r in records],
                 [r["vertex_2d_px_mean"] for r in records], "mean projected vertex error (px)")


if __name__ == "__main__":
    main()
