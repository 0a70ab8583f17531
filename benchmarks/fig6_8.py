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

    .venv/bin/python benchmarks/fig6_8.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

import dataclasses

import numpy as np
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


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    frequency, n_frames = (3, 40) if args.quick else (5, 120)
    template, model = hand_model(frequency)
    topology = template.topology
    view = View.create(np.eye(3), 1.3, (SHAPE[1] / 2, SHAPE[0] / 2))
    base = Track3DOptions(n_samples=21, spacing=1.0, polarity=-1)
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
    write_json(args.json, {"experiment": "fig6_8", "quick": args.quick, "vertices": v,
                           "frames": n_frames, "image_shape": list(SHAPE), "runs": records,
                           "machine": machine()})
    if args.plot:
        bar_plot(args.plot, [f"{r['scenario']}\n{r['setting']}\n{r['weights']}" for r in records],
                 [r["vertex_2d_px_mean"] for r in records], "mean projected vertex error (px)")


if __name__ == "__main__":
    main()
