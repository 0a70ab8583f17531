"""Scripted hand gesture sequences (Heap 1998, §4.1, §4.4.4, §5.1, §5.4) and the automatic
pipeline from their frames to a shape set.

A script is a list of `GestureStep`s: move to a gesture in `transition` frames, then hold it
for `hold` frames. Joint angles between keyframes follow a smoothstep (zero velocity at
each keyframe, as a hand pausing on a gesture); on top, a slow in-plane drift (translation,
rotation, scale: two sinusoids each, random phases) keeps the hand moving. Steps flagged
`sudden` are the discontinuities of Fig 5.1, played in `SUDDEN_FRAMES` frames:

- `"open" <-> "together"`: the fingers close together, the webs between them vanish and the
  boundary jumps from dipping between the fingers to running across their tops (top row);
- `"flat" <-> "side"`: the hand turns sideways and narrows to its side view (bottom row).

Speed: `speed` divides every duration (2: twice as fast); `step` renders every `step`-th
frame of the script (`step=8`: the thesis's 8x-speed sampling, §5.5). For a given key the
script does not depend on how many frames are asked for, so `hand_test_sequence(key, 300)`
frames `0, 8, ...` are `hand_test_sequence(key, 38, step=8)`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from .._validation import check_key, check_positive_float, check_positive_int, numpy_generator
from ..image import Silhouettes, extract_silhouettes
from ..image.internal import canvas_style, check_size
from ._hand2d import (
    _CLUTTER_CONTRAST,
    _HAND_STYLE,
    HandGeometry,
    HandPose,
    _clutter_level,
    _draw_hand,
    clutter_backdrop,
)

_d = np.deg2rad
_STRAIGHT = (tuple(_d([5.0, 5.0, 3.0])),) * 4
_CURLED = tuple(_d([85.0, 95.0, 60.0]))
_SPREAD = tuple(_d([-12.0, -4.0, 4.0, 13.0]))
_TOGETHER = (0.0, 0.0, 0.0, 0.0)

GESTURES: dict = {
    "open": HandPose(abduction=_SPREAD, flexion=_STRAIGHT, thumb=tuple(_d([55.0, 5.0, 5.0]))),
    "together": HandPose(abduction=_TOGETHER, flexion=_STRAIGHT,
                         thumb=tuple(_d([55.0, 5.0, 5.0]))),
    "flat": HandPose(abduction=_TOGETHER, flexion=_STRAIGHT, thumb=tuple(_d([10.0, 5.0, 5.0]))),
    "fist": HandPose(abduction=_TOGETHER, flexion=(_CURLED,) * 4,
                     thumb=tuple(_d([20.0, 40.0, 45.0]))),
    "point": HandPose(abduction=_TOGETHER, flexion=(_STRAIGHT[0],) + (_CURLED,) * 3,
                      thumb=tuple(_d([20.0, 40.0, 45.0]))),
    "thumb_out": HandPose(abduction=_TOGETHER, flexion=(_CURLED,) * 4,
                          thumb=tuple(_d([60.0, 0.0, 5.0]))),
    "side": HandPose(abduction=_TOGETHER, flexion=_STRAIGHT, thumb=tuple(_d([10.0, 5.0, 5.0])),
                     yaw=float(_d(80.0))),
}
"""The named gestures (joint angles; the in-plane pose is the default, drift is added)."""

THREE_GESTURES = ("flat", "fist", "point")
"""The 'three gesture' hand of §4.1, Fig 4.1: a flat palm, a fist, a pointing gesture."""

SMOOTH_TRANSITIONS = frozenset(map(frozenset, [
    ("open", "fist"), ("open", "point"), ("fist", "point"), ("fist", "thumb_out"),
    ("point", "thumb_out"), ("flat", "fist"), ("flat", "point"), ("flat", "together"),
]))
"""Gesture pairs the training sequence moves between smoothly (thumb in/out included)."""

SUDDEN_TRANSITIONS = frozenset(map(frozenset, [("open", "together"), ("flat", "side")]))
"""Gesture pairs whose silhouette changes suddenly (Fig 5.1): webs vanish, hand turns."""

SUDDEN_FRAMES = 2  # frames a sudden change takes at speed 1
SUDDEN_WEIGHT = 3.0  # how much the training walk favours a sudden move over a smooth one
_FLEX_JITTER = _d(3.0)
_THUMB_JITTER = _d(4.0)


class GestureStep(NamedTuple):
    """Move to `gesture` in `transition` frames, then hold it `hold` frames. `sudden` marks
    a discontinuous change (Fig 5.1); durations are at speed 1. `fraction` in (0, 1]: go
    only that fraction of the way from the current pose to the gesture's (a partial change,
    for sweeping a change's size; the frames are still labelled `gesture`)."""

    gesture: str
    transition: int
    hold: int
    sudden: bool = False
    fraction: float = 1.0


class HandSequence(NamedTuple):
    """Rendered hand frames with their ground truth.

    **Fields:**
    - `frames`: `(T, H, W)` uint8 images (bright hand, dark surface).
    - `contours`: `T` ground-truth outlines (`HandFrame.contour`).
    - `tips`: `(T, 5, 2)` fingertips (index, middle, ring, little, thumb).
    - `labels`: `T` gesture names: the gesture held, or during a transition the nearer of
      the two gestures in time.
    - `phase`: `T` of `"hold"`, `"transition"` (smooth) or `"sudden"`.
    - `changes`: `(K,)` int64 frames at which a sudden change starts (within the returned,
      subsampled frames).
    - `poses`: `(T, POSE_SIZE)` float64 pose vectors (`HandPose.from_vector`).
    """

    frames: np.ndarray
    contours: tuple
    tips: np.ndarray
    labels: tuple
    phase: tuple
    changes: np.ndarray
    poses: np.ndarray


class HandShapeSet(NamedTuple):
    """An automatically collected hand shape set (§4.4.4).

    **Fields:**
    - `shapes`: `(E, N, 2)` float32 landmarks of the frames whose silhouette was `"ok"`.
    - `labels`: `E` gesture labels of those frames; `frame_index`: `(E,)` their frames.
    - `silhouettes`: the full per-frame result (every frame, with its status).
    """

    shapes: np.ndarray
    labels: tuple
    frame_index: np.ndarray
    silhouettes: Silhouettes


def _keyframe(name: str, rng: np.random.Generator) -> np.ndarray:
    """A gesture's pose vector with small random variation (the same person never makes
    exactly the same gesture twice); closed-together fingers stay closed."""
    v = GESTURES[name].to_vector()
    v[0:4] *= rng.uniform(0.85, 1.15)
    v[4:16] += rng.normal(0.0, _FLEX_JITTER, 12)
    v[16:19] += rng.normal(0.0, _THUMB_JITTER, 3)
    return v


class _Drift(NamedTuple):
    amp: np.ndarray  # (4, 2): rotation, scale, x, y; two sinusoids each
    period: np.ndarray
    phase: np.ndarray

    def __call__(self, t: np.ndarray) -> np.ndarray:
        w = 2 * np.pi * t[:, None, None] / self.period[None]
        return np.sum(self.amp[None] * np.sin(w + self.phase[None]), axis=-1)


def _drift(rng: np.random.Generator, amount: float) -> _Drift:
    scale = np.array([_d(5.0), 0.03, 12.0, 4.0])[:, None] * amount
    return _Drift(scale * rng.uniform(0.5, 1.0, (4, 2)), rng.uniform(90.0, 260.0, (4, 2)),
                  rng.uniform(0.0, 2 * np.pi, (4, 2)))


def _play(steps, n_script: int, speed: float, start: np.ndarray, rng: np.random.Generator):
    """Per-frame pose vectors, labels, phases and sudden-change frames of a script, cut
    to `n_script` frames (script time, before subsampling)."""
    poses, labels, phase, changes = [], [], [], []
    current, name = start, None
    for st in steps:
        target = _keyframe(st.gesture, rng)
        if st.fraction != 1.0:
            target = current + st.fraction * (target - current)
        base = SUDDEN_FRAMES if st.sudden else st.transition
        n_move = max(1, int(round(base / speed)))
        n_hold = max(0, int(round(st.hold / speed)))
        if st.sudden:
            changes.append(len(poses))
        s = np.arange(1, n_move + 1) / n_move
        s = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at the keyframes
        poses.extend(current + s[:, None] * (target - current))
        for j in range(n_move):
            labels.append(st.gesture if (name is None or 2 * (j + 1) >= n_move) else name)
        phase.extend(["sudden" if st.sudden else "transition"] * n_move)
        poses.extend([target] * n_hold)
        labels.extend([st.gesture] * n_hold)
        phase.extend(["hold"] * n_hold)
        current, name = target, st.gesture
        if len(poses) >= n_script:
            break
    if len(poses) < n_script:
        raise ValueError(f"steps: the script holds {len(poses)} frames, {n_script} needed")
    changes = [c for c in changes if c < n_script]
    return np.asarray(poses[:n_script]), labels[:n_script], phase[:n_script], changes


def hand_sequence(
    key,
    steps,
    n_frames: int,
    *,
    speed: float = 1.0,
    step: int = 1,
    drift: float = 1.0,
    size: tuple[int, int] = (240, 320),
    geometry: HandGeometry | None = None,
    **style,
) -> HandSequence:
    """Render a gesture script (see the module docstring).

    **Arguments:**
    - `key`: a `jax.random` key: the gestures' small variations, the drift, the clutter and
      the noise. Same key, same sequence.
    - `steps`: `GestureStep`s (gesture names from `GESTURES`); the first is reached from
      itself, so it starts as a hold.
    - `n_frames`: how many frames to render (after subsampling).
    - `speed`, `step`: see the module docstring. `drift`: in-plane drift amplitude (0: none,
      1: about ±12 px, ±5°, ±3% scale).
    - `size`, `geometry` and the rendering keywords `style` (`background`, `foreground`,
      `blur`, `noise`, `clutter`): as `render_hand`, with its defaults (the clutter is one
      fixed surface for the whole sequence).

    **Returns:** a `HandSequence`.
    """
    n_frames = check_positive_int(n_frames, "n_frames")
    step = check_positive_int(step, "step")
    speed = check_positive_float(speed, "speed")
    drift = check_positive_float(drift, "drift", allow_zero=True)
    size, style = check_size(size, minimum=16), canvas_style(style, _HAND_STYLE)
    steps = [GestureStep(*s) if not isinstance(s, GestureStep) else s for s in steps]
    if not steps:
        raise ValueError("steps: expected at least one GestureStep, got none")
    for st in steps:
        if st.gesture not in GESTURES:
            raise ValueError(f"steps: unknown gesture {st.gesture!r}; expected one of "
                             f"{tuple(GESTURES)}")
        if not 0.0 < float(st.fraction) <= 1.0:
            raise ValueError(f"steps: a GestureStep's fraction must be in (0, 1], got "
                             f"{st.fraction!r}")
    k_script, k_drift, k_scene, k_noise = jax.random.split(check_key(key), 4)
    rng = numpy_generator(k_script)
    n_script = (n_frames - 1) * step + 1
    start = _keyframe(steps[0].gesture, rng)
    poses, labels, phase, changes = _play(steps, n_script, speed, start, rng)
    t = np.arange(n_script, dtype=np.float64)
    poses = poses.copy()
    poses[:, 20:24] += _drift(numpy_generator(k_drift), drift)(t)
    keep = np.arange(0, n_script, step)
    poses = poses[keep]
    # a change belongs to the first rendered frame at or after it
    changes = np.unique(np.ceil(np.asarray(changes, np.float64) / step)).astype(np.int64)
    changes = changes[changes < n_frames]
    level = _clutter_level(style, _CLUTTER_CONTRAST)
    scene = clutter_backdrop(k_scene, size, style.clutter, background=style.background,
                             level=level)
    noise_rng = numpy_generator(k_noise)  # one generator, drawn from frame after frame
    frames = np.empty((len(keep),) + size, np.uint8)
    contours, tips = [], []
    for i, v in enumerate(poses):
        f = _draw_hand(noise_rng, HandPose.from_vector(v), geometry, size, style, level, scene)
        frames[i] = f.image
        contours.append(f.contour)
        tips.append(f.tips)
    return HandSequence(frames, tuple(contours), np.stack(tips), tuple(labels[i] for i in keep),
                        tuple(phase[i] for i in keep), changes, poses)


def _hold(rng, lo: int, hi: int) -> int:
    return int(rng.integers(lo, hi + 1))


def three_gesture_steps(key, n_steps: int, *, transition: int = 24, hold: int = 8) -> list:
    """A script for the 'three gesture' hand (§4.1, Fig 4.1): flat palm, fist and pointing.
    It goes round the triangle one way, then the other (flat, fist, point, flat, point,
    fist, flat, ...), so every transition appears both ways within the first six moves;
    transitions and holds vary by ±25% about `transition` and `hold` frames."""
    rng = numpy_generator(key)
    n_steps = check_positive_int(n_steps, "n_steps")
    cycle = ("fist", "point", "flat", "point", "fist", "flat")
    steps = [GestureStep("flat", 1, _hold(rng, max(1, hold // 2), max(1, hold)))]
    for i in range(n_steps - 1):
        steps.append(GestureStep(cycle[i % 6],
                                 _hold(rng, int(0.75 * transition), int(1.25 * transition)),
                                 _hold(rng, int(0.75 * hold), int(1.25 * hold))))
    return steps


def training_steps(key, n_steps: int) -> list:
    """A continuous training script (§4.4.4, §5.4): a random walk over the gestures along
    `SMOOTH_TRANSITIONS` (12-30 frames) and `SUDDEN_TRANSITIONS` (2 frames), holding each
    gesture 4-16 frames. Each move is drawn with weight `w / (1 + u)`, `u` the times it was
    made so far and `w` 3 for a sudden move and 1 for a smooth one, never straight back where
    there is another way: so every move, and each discontinuity, recurs many times."""
    rng = numpy_generator(key)
    n_steps = check_positive_int(n_steps, "n_steps")
    edges = SMOOTH_TRANSITIONS | SUDDEN_TRANSITIONS
    current, previous = "open", None
    uses = dict.fromkeys(edges, 0)
    steps = [GestureStep(current, 1, _hold(rng, 4, 16))]
    for _ in range(n_steps - 1):
        options = sorted(g for g in GESTURES if frozenset((current, g)) in edges)
        if len(options) > 1 and previous in options:
            options.remove(previous)  # no straight back, unless it is the only way
        # rarely used moves are favoured, so every move recurs through the sequence
        weight = np.array([(SUDDEN_WEIGHT if frozenset((current, g)) in SUDDEN_TRANSITIONS
                            else 1.0) / (1.0 + uses[frozenset((current, g))]) for g in options])
        nxt = str(rng.choice(options, p=weight / weight.sum()))
        uses[frozenset((current, nxt))] += 1
        previous = current
        sudden = frozenset((current, nxt)) in SUDDEN_TRANSITIONS
        steps.append(GestureStep(nxt, SUDDEN_FRAMES if sudden else _hold(rng, 12, 30),
                                 _hold(rng, 4, 16), sudden))
        current = nxt
    return steps


def hand_test_steps(key, n_steps: int, *, change_every: int = 30, jump: float = 1.0) -> list:
    """An unseen test script (§5.4): a sudden change (webs vanishing or appearing, the hand
    turning sideways or back) about every `change_every` frames (±10%); between changes
    the hand holds, or moves smoothly between a flat palm and fingers together (thumb in /
    out), so a sudden change is always possible next.

    `jump` in (0, 1] sizes the changes: below 1 the hand starts at `"open"` or `"flat"`
    (drawn from the key) and alternates between a sudden move `jump` of the way to its
    partner (`"together"`, `"side"`) and a sudden move back, holding between them; so every
    change, there or back, is about `jump` of the full discontinuity."""
    rng = numpy_generator(key)
    n_steps = check_positive_int(n_steps, "n_steps")
    change_every = check_positive_int(change_every, "change_every", minimum=SUDDEN_FRAMES + 4)
    jump = check_positive_float(jump, "jump")
    if jump > 1.0:
        raise ValueError(f"jump: expected a fraction in (0, 1], got {jump!r}")
    sudden_from = {"open": "together", "together": "open", "flat": "side", "side": "flat"}
    if jump < 1.0:
        return _partial_steps(rng, n_steps, change_every, jump, sudden_from)
    smooth_to = {"together": "flat", "flat": "together"}
    current = "open"
    steps = [GestureStep(current, 1, change_every - SUDDEN_FRAMES)]
    while len(steps) < n_steps:
        gap = _hold(rng, int(0.9 * change_every), int(np.ceil(1.1 * change_every)))
        current = sudden_from[current]
        rest = gap - SUDDEN_FRAMES
        if current in smooth_to and rest > 16 and rng.uniform() < 0.6:
            n_move = _hold(rng, 8, min(16, rest - 4))
            pause = _hold(rng, 1, rest - n_move - 1)
            steps.append(GestureStep(current, SUDDEN_FRAMES, pause, True))
            current = smooth_to[current]
            steps.append(GestureStep(current, n_move, rest - n_move - pause))
        else:
            steps.append(GestureStep(current, SUDDEN_FRAMES, rest, True))
    return steps


def _partial_steps(rng, n_steps: int, change_every: int, jump: float, partner: dict) -> list:
    base = str(rng.choice(["open", "flat"]))
    steps = [GestureStep(base, 1, change_every - SUDDEN_FRAMES)]
    while len(steps) < n_steps:
        gap = _hold(rng, int(0.9 * change_every), int(np.ceil(1.1 * change_every)))
        out = len(steps) % 2 == 1
        steps.append(GestureStep(partner[base] if out else base, SUDDEN_FRAMES,
                                 gap - SUDDEN_FRAMES, True, jump if out else 1.0))
    return steps


def _steps_for(n_script_frames: float, make, key, per_step: float, **kw) -> list:
    # enough steps to cover the script (the walk is a prefix-stable function of the key)
    return make(key, max(2, int(np.ceil(1.5 * n_script_frames / per_step)) + 4), **kw)


def three_gestures(key, n_frames: int = 400, *, transition: int = 24, hold: int = 8,
                   speed: float = 1.0, step: int = 1, **render) -> HandSequence:
    """The 'three gesture' training data of §4.1 (Fig 4.1): flat palm, fist, pointing and
    the transitions between them. `render` takes `hand_sequence`'s rendering options."""
    k_steps, k_seq = jax.random.split(check_key(key))
    n_script = (check_positive_int(n_frames, "n_frames") - 1) * step + 1
    steps = _steps_for(n_script / speed, three_gesture_steps, k_steps, transition + hold,
                       transition=transition, hold=hold)
    return hand_sequence(k_seq, steps, n_frames, speed=speed, step=step, **render)


def hand_training_sequence(key, n_frames: int = 1200, *, speed: float = 1.0, step: int = 1,
                           **render) -> HandSequence:
    """A continuous training sequence (default 1,200 frames) of smooth gesture changes
    (open hand, fist, pointing, thumb in/out) and sudden ones (webs vanishing, turning
    sideways): the automatically collected hand data of §4.4.4 and §5.4."""
    k_steps, k_seq = jax.random.split(check_key(key))
    n_script = (check_positive_int(n_frames, "n_frames") - 1) * step + 1
    steps = _steps_for(n_script / speed, training_steps, k_steps, 10.0)
    return hand_sequence(k_seq, steps, n_frames, speed=speed, step=step, **render)


def hand_test_sequence(key, n_frames: int = 300, *, change_every: int = 30, speed: float = 1.0,
                       step: int = 1, jump: float = 1.0, **render) -> HandSequence:
    """An unseen test sequence (§5.4) with a sudden shape change about every
    `change_every` frames (at speed 1, before `step` subsampling); `jump` < 1 makes every
    change that fraction of the full discontinuity (`hand_test_steps`)."""
    k_steps, k_seq = jax.random.split(check_key(key))
    n_script = (check_positive_int(n_frames, "n_frames") - 1) * step + 1
    steps = _steps_for(n_script / speed, hand_test_steps, k_steps, 0.5 * change_every,
                       change_every=change_every, jump=jump)
    return hand_sequence(k_seq, steps, n_frames, speed=speed, step=step, **render)


def hand_shape_set(sequence: HandSequence, n_landmarks: int = 100, **extract) -> HandShapeSet:
    """The automatic pipeline of §4.4.4 on rendered frames: silhouettes, then `n_landmarks`
    landmarks equally spaced round each (`image.extract_silhouettes`, entering from the
    bottom edge; `extract` passes its options), keeping the `"ok"` frames. The landmarks
    are left to slide along the boundary, as the thesis's were."""
    sil = extract_silhouettes(sequence.frames, n_landmarks, **extract)
    idx = sil.frame_index[sil.valid]
    return HandShapeSet(sil.shapes, tuple(sequence.labels[i] for i in idx), idx, sil)

