"""Fig 6.12 and §6.5.1: one view against two, with the second seen in a mirror
(Heap 1998, §6.5.1, Figs 6.10-6.12).

One camera sees the hand directly and, beside it, in a plane mirror standing at 45° (a side
view whose transform includes a reflection: `mirror_stereo_rig`); both silhouettes are in
one image. The 3D hand PDM is tracked twice on the same frames: from the direct view alone,
and from both views with their evidence mapped into world coordinates and combined (where a
vertex has evidence in both, the stronger is kept), then the one update of §6.3.2. Two
motions: depth translation with a roll about the hand's long axis (what one view cannot
see: depth, and the sign of an out-of-plane turn), and the in-plane motion of fig6_8.
Reported: mean posed-vertex error in 3D (mm), depth error (mm), rotation error (deg),
scale error, frames per second. The outcome lines judge the thesis's claim on the depth
and roll motion: two views resolve what one cannot when they lower its depth, rotation and
3D vertex errors.

    .venv/bin/python benchmarks/fig6_12.py [--quick] [--json PATH] [--plot PATH]
"""

from __future__ import annotations

from _claims import claim, report
from _common import machine, parser, table, write_json
from _hand3d_tracking import bar_plot, errors, frames_of, hand_model, motion, run

from jaxshape.mesh import Track3DOptions, mirror_stereo_rig

SHAPE = (320, 640)


def claims(results: dict, quick: bool) -> list[dict]:
    """The thesis's claim of §6.5.1 from the tracking runs (`results["runs"]`: one record per
    motion and view set, with `errors`' numbers): on the motion one view cannot see (depth
    translation with a roll about the long axis), two views give smaller errors than the
    direct view alone. A --quick run (40 frames: the motion three times as fast per frame,
    and a coarser mesh) tests none of it."""
    runs = {(r["motion"], r["views"]): r for r in results["runs"]}
    one, two = runs[("depth + roll", "one view")], runs[("depth + roll", "two views")]
    out = []
    for key, text, what, unit in (
            ("depth_error_mean", "two views resolve the depth one view cannot see",
             "depth error", "mm"),
            ("rotation_deg_mean", "two views resolve the out-of-plane roll's ambiguity",
             "rotation error", "deg"),
            ("vertex_3d_mean", "two views track the 3D hand better than one",
             "3D vertex error", "mm")):
        ratio = two[key] / one[key]
        out.append(claim(
            text, "helps resolve the ambiguities", ratio, held=ratio < 1.0, tested=not quick,
            note=f"depth translation with a roll: mean {what} with two views / one "
                 f"({two[key]:.2f} / {one[key]:.2f} {unit}); held under 1"))
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    frequency, n_frames = (3, 40) if args.quick else (5, 120)
    template, model = hand_model(frequency)
    topology = template.topology
    direct, mirrored = mirror_stereo_rig(SHAPE, scale=1.3)
    motions = {
        "depth + roll": motion(n_frames, shift=(0.0, 0.0, 30.0), roll_deg=35.0, model=model),
        "in-plane": motion(n_frames, shift=(20.0, 15.0, 0.0), turn_deg=20.0, scale=0.1,
                           model=model),
    }
    rows, records = [], []
    for name, truth in motions.items():
        frames = frames_of(model, topology, truth, (direct, mirrored), SHAPE, seed=args.seed)
        for label, views, opts in (  # the edge search: _hand3d_tracking.MEASURE
            ("one view", (direct,), Track3DOptions()),
            ("two views", (direct, mirrored), Track3DOptions()),
            ("one view, fixed scale", (direct,), Track3DOptions(fixed_scale=True)),
        ):
            result, fps, compile_s = run(model, topology, frames, truth, views, opts)
            e = errors(model, result, truth, direct)
            records.append({"motion": name, "views": label, "fps": fps, "compile_s": compile_s,
                            **e})
            rows.append([name, label, f"{e['vertex_3d_mean']:.2f}",
                         f"{e['depth_error_mean']:.2f}", f"{e['rotation_deg_mean']:.1f}",
                         f"{100 * e['scale_error_mean']:.1f}", f"{e['shape_mean']:.2f}",
                         f"{e['evidence_vertices_mean']:.0f}", f"{fps:.0f}"])
    print(f"Fig 6.12: {topology.n_vertices}-vertex 3D hand PDM, {n_frames} frames "
          f"{SHAPE[1]}x{SHAPE[0]} holding a direct and a mirrored (45°) view")
    print(table(rows, ["motion", "views", "3D err", "depth err", "rot deg", "scale err %",
                       "shape err", "evidence", "fps"]))
    claim_list = report(claims({"runs": records}, args.quick))
    write_json(args.json, {"experiment": "fig6_12", "quick": args.quick, "frames": n_frames,
                           "vertices": topology.n_vertices, "image_shape": list(SHAPE),
                           "runs": records, "claims": claim_list, "machine": machine()})
    if args.plot:
        bar_plot(args.plot, [f"{r['motion']}\n{r['views']}" for r in records],
                 [r["vertex_3d_mean"] for r in records], "mean 3D vertex error (mm)")


if __name__ == "__main__":
    main()
