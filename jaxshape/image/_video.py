"""Video in and out (OpenCV): frames read in order from a video file or a folder of images,
annotated videos and image sequences written atomically, and the automatic pipeline from a
video to landmarks (Heap 1998, §4.4.4: "hand shapes were sampled directly from a live video
stream").

Frames come back as uint8: `(H, W)` grey (OpenCV's BGR-to-grey) or `(H, W, 3)` BGR. Every
file is written to a temporary name in the target folder, then renamed onto it, so a failed
or interrupted write never leaves a half-written file (the house rule of `jaxshape.io`, done
here by hand because OpenCV's writer needs a file name, not an open file).
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from .._atomic import atomic_path
from .._validation import ArrayIn, check_positive_float, check_positive_int
from ._silhouette import Silhouettes, extract_silhouettes

VIDEO_EXTENSIONS = (".avi", ".mp4", ".m4v", ".mov", ".mkv")
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")
FOURCCS = {".avi": "MJPG", ".mp4": "mp4v", ".m4v": "mp4v", ".mov": "mp4v", ".mkv": "MJPG"}
"""The codec `write_video` uses for each extension; both ship with opencv-python-headless."""

CONTOUR_COLOUR = (0, 0, 255)  # BGR: red
LANDMARK_COLOUR = (0, 255, 0)  # green
START_COLOUR = (255, 255, 0)  # cyan: landmark 0


class VideoInfo(NamedTuple):
    """What `video_info` finds: `kind` (`"video"` or `"images"`), `n_frames` (for a video
    file the container's count, which some codecs only estimate), `size` `(H, W)`, `fps`
    (0 for images), `paths` (the image files in reading order; empty for a video)."""

    kind: str
    n_frames: int
    size: tuple
    fps: float
    paths: tuple


def _natural_key(name: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _image_files(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS),
                  key=lambda p: _natural_key(p.name))


def _open_video(path: Path) -> cv2.VideoCapture:
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the video file is empty (0 bytes)")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise ValueError(f"{path}: cannot be read as a video (OpenCV could not open it)")
    return cap


def _read_image(path: Path, grey: bool) -> np.ndarray:
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the image file is empty (0 bytes)")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError(f"{path}: cannot be read as an image")
    return img


def video_info(source: str | os.PathLike) -> VideoInfo:
    """Frame count, size and rate of a video file or image folder, checking it can be read
    (its first frame is decoded).

    **Raises:** `FileNotFoundError` when `source` does not exist; `ValueError` when it is an
    empty file, cannot be decoded, holds no frames, or is a folder with no images.
    """
    path = Path(source)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such video file or image folder")
    if path.is_dir():
        files = _image_files(path)
        if not files:
            raise ValueError(f"{path}: the folder holds no images ({', '.join(IMAGE_EXTENSIONS)})")
        first = _read_image(files[0], True)
        return VideoInfo("images", len(files), tuple(first.shape[:2]), 0.0,
                         tuple(str(f) for f in files))
    cap = _open_video(path)
    try:
        ok, frame = cap.read()
        if not ok or frame is None:
            raise ValueError(f"{path}: the video holds no readable frames")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        return VideoInfo("video", max(n, 1), tuple(frame.shape[:2]),
                         float(cap.get(cv2.CAP_PROP_FPS)), ())
    finally:
        cap.release()


def iter_frames(
    source: str | os.PathLike,
    *,
    grey: bool = True,
    step: int = 1,
    max_frames: int | None = None,
    progress: bool = True,
) -> Iterator[np.ndarray]:
    """Frames of a video file (`.mp4`, `.avi`, ... via `cv2.VideoCapture`) or of a folder of
    images (sorted by name, numbers in names compared as numbers), in order.

    The source is checked at once (`video_info`), so a missing, empty or unreadable file
    raises here, not at the first `next`.

    **Arguments:**
    - `source`: a video file or a folder of images.
    - `grey`: `(H, W)` grey frames (default) or `(H, W, 3)` BGR.
    - `step`: yield every `step`-th frame (skipped video frames are grabbed, not decoded).
    - `max_frames`: stop after this many frames.
    - `progress`: show a tqdm progress bar.

    **Returns:** an iterator of uint8 frames.

    **Raises:** as `video_info`; while iterating, `ValueError` for an image that cannot be
    read or whose size differs from the first's.
    """
    info = video_info(source)
    step = check_positive_int(step, "step")
    if max_frames is not None:
        max_frames = check_positive_int(max_frames, "max_frames")
    total = -(-info.n_frames // step)
    if max_frames is not None:
        total = min(total, max_frames)
    return _frames(Path(source), info, grey, step, max_frames, progress, total)


def _frames(path, info, grey, step, max_frames, progress, total):
    from tqdm.auto import tqdm

    bar = tqdm(total=total, desc=path.name, unit="frame", disable=not progress)
    count = 0
    try:
        if info.kind == "images":
            for f in info.paths[::step]:
                img = _read_image(Path(f), grey)
                if img.shape[:2] != info.size:
                    raise ValueError(f"{f}: size {img.shape[:2]} differs from the first "
                                     f"image's {info.size}")
                yield img
                bar.update()
                count += 1
                if max_frames is not None and count >= max_frames:
                    return
            return
        cap = _open_video(path)
        try:
            index = 0
            while True:
                if index % step:
                    if not cap.grab():
                        return
                    index += 1
                    continue
                ok, frame = cap.read()
                if not ok or frame is None:
                    return
                index += 1
                yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if grey else frame
                bar.update()
                count += 1
                if max_frames is not None and count >= max_frames:
                    return
        finally:
            cap.release()
    finally:
        bar.close()


def read_frames(source: str | os.PathLike, *, grey: bool = True, step: int = 1,
                max_frames: int | None = None, progress: bool = True) -> np.ndarray:
    """All frames of a video file or image folder as one array: `(T, H, W)` (grey) or
    `(T, H, W, 3)` (BGR) uint8. Arguments and errors as `iter_frames`."""
    frames = list(iter_frames(source, grey=grey, step=step, max_frames=max_frames,
                              progress=progress))
    if not frames:
        raise ValueError(f"{source}: the video holds no readable frames")
    return np.stack(frames)


# ------------------------------------------------------------------------ drawing


def _to_bgr(frame) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8:
        if not np.issubdtype(arr.dtype, np.floating):
            raise ValueError(f"frame: expected uint8 or float pixels, got dtype {arr.dtype}")
        arr = np.clip(np.rint(np.nan_to_num(arr) * 255.0), 0, 255).astype(np.uint8)
    if arr.ndim == 2:
        return cv2.cvtColor(arr, cv2.COLOR_GRAY2BGR)
    if arr.ndim == 3 and arr.shape[2] == 3:
        return np.ascontiguousarray(arr)
    raise ValueError(f"frame: expected an (H, W) or (H, W, 3) image, got shape {arr.shape}")


def _fixed(points: np.ndarray) -> np.ndarray:
    return np.round(points * 16.0).astype(np.int32)


def annotate(
    frame: ArrayIn,
    contour: ArrayIn | None = None,
    landmarks: ArrayIn | None = None,
    *,
    closed: bool = False,
    radius: float = 1.5,
) -> np.ndarray:
    """A frame with a contour (red polyline) and landmarks (green dots, landmark 0 cyan and
    larger, so the start point and direction show) drawn on it, anti-aliased at sub-pixel
    positions. NaN landmarks (failed frames) are skipped.

    **Arguments:**
    - `frame`: `(H, W)` grey or `(H, W, 3)` BGR, uint8 or float in `[0, 1]`.
    - `contour`: `(M, 2)` polyline `(x, y)`; `closed` joins its ends.
    - `landmarks`: `(N, 2)` points.
    - `radius`: the dots' radius in pixels.

    **Returns:** `(H, W, 3)` uint8 BGR.
    """
    img = _to_bgr(frame).copy()
    if contour is not None:
        c = np.asarray(contour, np.float64)
        c = c[np.all(np.isfinite(c), axis=1)] if c.ndim == 2 else c
        if c.ndim == 2 and len(c) >= 2:
            cv2.polylines(img, [_fixed(c).reshape(-1, 1, 2)], bool(closed), CONTOUR_COLOUR, 1,
                          cv2.LINE_AA, shift=4)
    if landmarks is not None:
        lm = np.asarray(landmarks, np.float64).reshape(-1, 2)
        r = max(1, int(round(radius * 16)))
        for i, p in enumerate(lm):
            if np.all(np.isfinite(p)):
                colour, rr = (START_COLOUR, 2 * r) if i == 0 else (LANDMARK_COLOUR, r)
                cv2.circle(img, tuple(int(v) for v in _fixed(p)), rr, colour, -1, cv2.LINE_AA,
                           shift=4)
    return img


def _annotated(frames, contours, landmarks, closed, silhouettes):
    if silhouettes is not None:
        contours = silhouettes.contours if contours is None else contours
        landmarks = silhouettes.landmarks if landmarks is None else landmarks
        closed = silhouettes.closed
    for i, frame in enumerate(frames):
        c = contours[i] if contours is not None else None
        lm = landmarks[i] if landmarks is not None else None
        yield annotate(frame, c, lm, closed=closed)


def write_video(
    path: str | os.PathLike,
    frames: Iterable,
    *,
    fps: float = 25.0,
    fourcc: str | None = None,
    contours=None,
    landmarks: ArrayIn | None = None,
    closed: bool = False,
    silhouettes: Silhouettes | None = None,
    progress: bool = False,
) -> str:
    """Write frames as a colour video, optionally annotated (`annotate`), atomically.

    **Arguments:**
    - `path`: the file; its extension picks the codec (`FOURCCS`: `.avi` MJPG, `.mp4` mp4v).
    - `frames`: `(T, H, W)` / `(T, H, W, 3)` array or iterable of frames (uint8 or float in
      `[0, 1]`), all the same size.
    - `fps`: frames per second; `fourcc`: a four-character codec to use instead.
    - `contours`, `landmarks`, `closed`: per-frame contours and `(T, N, 2)` landmarks to draw;
      or `silhouettes`: a `Silhouettes` whose contours and landmarks are drawn.
    - `progress`: show a tqdm progress bar.

    **Returns:** `path` as a string.

    **Raises:** `ValueError` for no frames, frames of different sizes, or a codec OpenCV
    cannot write here; `FileNotFoundError` when the folder does not exist.
    """
    from tqdm.auto import tqdm

    path = Path(path)
    ext = path.suffix.lower()
    if fourcc is None:
        if ext not in FOURCCS:
            raise ValueError(f"path: expected a video extension in {tuple(FOURCCS)}, got "
                             f"{path.name!r} (or pass fourcc=)")
        fourcc = FOURCCS[ext]
    if not isinstance(fourcc, str) or len(fourcc) != 4:
        raise ValueError(f"fourcc: expected a four-character code such as 'MJPG', got {fourcc!r}")
    fps = check_positive_float(fps, "fps")
    total = len(frames) if hasattr(frames, "__len__") else None
    with atomic_path(path, ext or ".avi") as tmp:
        writer, size, n = None, None, 0
        try:
            for img in tqdm(_annotated(frames, contours, landmarks, closed, silhouettes),
                            total=total, desc=path.name, unit="frame", disable=not progress):
                if writer is None:
                    size = img.shape[:2]
                    writer = cv2.VideoWriter(tmp, cv2.VideoWriter_fourcc(*fourcc), fps,
                                             (size[1], size[0]), True)
                    if not writer.isOpened():
                        raise ValueError(f"fourcc: OpenCV cannot write {fourcc!r} to a "
                                         f"{ext or 'extension-less'} file here")
                elif img.shape[:2] != size:
                    raise ValueError(f"frames: frame {n} is {img.shape[:2]}, the first was "
                                     f"{size}")
                writer.write(img)
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if n == 0:
            raise ValueError("frames: expected at least one frame, got none")
    return str(path)


def write_images(
    folder: str | os.PathLike,
    frames: Iterable,
    *,
    pattern: str = "frame_{:05d}.png",
    contours=None,
    landmarks: ArrayIn | None = None,
    closed: bool = False,
    silhouettes: Silhouettes | None = None,
) -> list[str]:
    """Write frames as numbered images (each atomically), annotated when any of
    `contours`, `landmarks`, `silhouettes` is given (then in colour, else as they are).

    **Arguments:**
    - `folder`: created if missing.
    - `pattern`: file name for frame `i`, `pattern.format(i)`; its extension picks the
      format (`.png` is lossless, so the frames read back exactly).
    - the rest: as `write_video`.

    **Returns:** the written paths, in order.
    """
    folder = Path(folder)
    try:
        name0 = pattern.format(0)
    except (IndexError, KeyError, ValueError) as exc:
        raise ValueError(f"pattern: expected a format string like 'frame_{{:05d}}.png', got "
                         f"{pattern!r} ({exc})") from None
    ext = Path(name0).suffix.lower()
    if ext not in IMAGE_EXTENSIONS:
        raise ValueError(f"pattern: expected an image extension in {IMAGE_EXTENSIONS}, got "
                         f"{name0!r}")
    folder.mkdir(parents=True, exist_ok=True)
    annotated = contours is not None or landmarks is not None or silhouettes is not None
    source = _annotated(frames, contours, landmarks, closed, silhouettes) if annotated else (
        _to_bgr(f) if np.asarray(f).ndim == 3 else _to_bgr(f)[:, :, 0] for f in frames)
    paths = []
    for i, img in enumerate(source):
        ok, buf = cv2.imencode(ext, img)
        if not ok:
            raise ValueError(f"pattern: OpenCV cannot encode {ext} images")
        target = folder / pattern.format(i)
        with atomic_path(target, ext) as tmp:
            with open(tmp, "wb") as f:
                f.write(buf.tobytes())
                f.flush()
                os.fsync(f.fileno())
        paths.append(str(target))
    if not paths:
        raise ValueError("frames: expected at least one frame, got none")
    return paths


def silhouettes_from_video(
    source: str | os.PathLike,
    n_landmarks: int = 100,
    *,
    step: int = 1,
    max_frames: int | None = None,
    progress: bool = True,
    **extract,
) -> Silhouettes:
    """The automatic pipeline of §4.4.4: read a video (or image folder), find each frame's
    silhouette and place `n_landmarks` equally spaced landmarks on it
    (`extract_silhouettes`, whose options `extract` passes on; colour channels other than
    grey need `channel=`). `frame_index` is the index in the video (`step` apart).
    `result.shapes` is the training set for `PDM.fit` / `HPDM.fit`."""
    grey = extract.get("channel", "grey") == "grey"
    frames = iter_frames(source, grey=grey, step=step, max_frames=max_frames, progress=progress)
    sil = extract_silhouettes(frames, n_landmarks, **extract)
    return sil._replace(frame_index=sil.frame_index * check_positive_int(step, "step"))
