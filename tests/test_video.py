"""Video and image-sequence I/O (image/_video): round trips, annotation, clear errors,
atomic writes, and the video -> silhouettes -> landmarks pipeline."""

import os

import cv2
import numpy as np
import pytest

from jaxshape import data, image


@pytest.fixture(scope="module")
def clip():
    """A short rendered hand clip with its silhouettes."""
    import jax

    seq = data.three_gestures(jax.random.key(3), 12, transition=6, hold=2)
    return seq, image.extract_silhouettes(seq.frames)


@pytest.mark.parametrize("ext,fourcc", [(".avi", "MJPG"), (".mp4", "mp4v")])
def test_video_round_trip(tmp_path, clip, ext, fourcc):
    seq, _ = clip
    path = tmp_path / f"hand{ext}"
    assert image.FOURCCS[ext] == fourcc
    assert image.write_video(path, seq.frames, fps=20) == str(path)
    info = image.video_info(path)
    assert info.kind == "video" and info.n_frames == 12 and info.size == (240, 320)
    assert info.fps == pytest.approx(20.0)
    back = image.read_frames(path, progress=False)
    assert back.shape == (12, 240, 320) and back.dtype == np.uint8
    # lossy codecs, but the same pictures
    diff = np.abs(back.astype(np.int16) - seq.frames.astype(np.int16))
    assert diff.mean() < 4.0
    colour = image.read_frames(path, grey=False, progress=False)
    assert colour.shape == (12, 240, 320, 3)
    assert [p for p in os.listdir(tmp_path) if p.startswith(".")] == []  # no temp left


def test_iter_frames_step_and_limit(tmp_path, clip):
    seq, _ = clip
    path = image.write_video(tmp_path / "c.avi", seq.frames)
    frames = list(image.iter_frames(path, step=3, progress=True))
    assert len(frames) == 4
    first = image.read_frames(path, progress=False)
    np.testing.assert_array_equal(np.stack(frames), first[::3])
    assert len(image.read_frames(path, max_frames=5, progress=False)) == 5


def test_image_folder_round_trip_in_natural_order(tmp_path, clip):
    seq, _ = clip
    paths = image.write_images(tmp_path / "frames", seq.frames, pattern="f{}.png")
    assert len(paths) == 12
    # 'f10.png' sorts after 'f9.png' by number, not by character
    info = image.video_info(tmp_path / "frames")
    assert info.kind == "images" and info.n_frames == 12 and info.size == (240, 320)
    assert [os.path.basename(p) for p in info.paths] == [f"f{i}.png" for i in range(12)]
    back = image.read_frames(tmp_path / "frames", progress=False)
    np.testing.assert_array_equal(back, seq.frames)  # PNG is lossless


def test_annotated_video_and_images_show_contour_and_landmarks(tmp_path, clip):
    seq, sil = clip
    path = image.write_video(tmp_path / "a.avi", seq.frames, silhouettes=sil)
    back = image.read_frames(path, grey=False, progress=False).astype(np.int16)
    plain = seq.frames.astype(np.int16)
    lm = np.round(sil.landmarks[5, 1:]).astype(int)
    px = back[5, lm[:, 1], lm[:, 0]]
    # green dots on a grey hand: green well above red and blue there
    assert np.median(px[:, 1] - px[:, 2]) > 60 and np.median(px[:, 1] - px[:, 0]) > 60
    assert np.abs(back[5, 20:60, 20:60].mean(-1) - plain[5, 20:60, 20:60]).mean() < 4
    imgs = image.write_images(tmp_path / "ann", seq.frames[:2], silhouettes=sil)
    first = cv2.imread(imgs[0])
    p0 = np.round(sil.landmarks[0, 0]).astype(int)
    b, g, r = first[p0[1], p0[0]]
    assert b > 200 and g > 200 and r < 80  # landmark 0 is drawn cyan
    ann = image.annotate(seq.frames[0], sil.contours[0], sil.landmarks[0])
    assert ann.shape == (240, 320, 3) and ann.dtype == np.uint8
    # NaN landmarks (failed frames) are skipped, not drawn at the origin
    blank = image.annotate(np.zeros((240, 320), np.float32), None, np.full((100, 2), np.nan))
    assert blank.max() == 0


def test_pipeline_video_to_landmarks(tmp_path, clip):
    seq, sil = clip
    path = image.write_images(tmp_path / "seq", seq.frames)  # lossless: same landmarks
    got = image.silhouettes_from_video(tmp_path / "seq", 100, progress=False)
    np.testing.assert_allclose(got.landmarks, sil.landmarks, atol=1e-4)
    assert len(path) == 12
    video = image.write_video(tmp_path / "seq.avi", seq.frames)
    lossy = image.silhouettes_from_video(video, 100, step=2, progress=False)
    np.testing.assert_array_equal(lossy.frame_index, np.arange(0, 12, 2))
    assert lossy.valid.all() and lossy.shapes.shape == (6, 100, 2)
    for lm, truth in zip(lossy.landmarks, seq.contours[::2]):
        assert image.distance_to_polyline(lm, truth).mean() < 1.0  # through MJPG, still < 1 px


def test_missing_empty_and_unreadable_sources(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such video"):
        image.iter_frames(tmp_path / "nope.mp4")
    empty = tmp_path / "empty.avi"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        image.read_frames(empty)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(ValueError, match="cannot be read as a video"):
        image.iter_frames(junk)  # raised at once, not at the first next()
    folder = tmp_path / "nothing"
    folder.mkdir()
    (folder / "notes.txt").write_text("no images here")
    with pytest.raises(ValueError, match="no images"):
        image.read_frames(folder)
    bad = tmp_path / "bad"
    bad.mkdir()
    cv2.imwrite(str(bad / "0.png"), np.zeros((8, 8), np.uint8))
    (bad / "1.png").write_bytes(b"not a png")
    frames = image.iter_frames(bad, progress=False)
    assert next(frames).shape == (8, 8)
    with pytest.raises(ValueError, match="cannot be read as an image"):
        next(frames)
    cv2.imwrite(str(bad / "1.png"), np.zeros((9, 8), np.uint8))
    with pytest.raises(ValueError, match="differs"):
        image.read_frames(bad, progress=False)


def test_writing_errors_leave_no_partial_file(tmp_path, clip):
    seq, _ = clip
    target = tmp_path / "keep.avi"
    image.write_video(target, seq.frames[:3])
    before = target.read_bytes()
    mixed = [seq.frames[0], seq.frames[1], np.zeros((100, 100), np.uint8)]
    with pytest.raises(ValueError, match="frame 2"):
        image.write_video(target, mixed)
    assert target.read_bytes() == before  # the old file is untouched
    with pytest.raises(ValueError, match="at least one frame"):
        image.write_video(tmp_path / "none.avi", [])
    assert not (tmp_path / "none.avi").exists()
    with pytest.raises(ValueError, match="extension"):
        image.write_video(tmp_path / "x.gif", seq.frames)
    with pytest.raises(ValueError, match="fourcc"):
        image.write_video(tmp_path / "x.avi", seq.frames, fourcc="TOOLONG")
    with pytest.raises(FileNotFoundError):
        image.write_video(tmp_path / "missing" / "x.avi", seq.frames)
    with pytest.raises(ValueError, match="pattern"):
        image.write_images(tmp_path / "imgs", seq.frames, pattern="frame_{:05d}.xyz")
    assert sorted(p for p in os.listdir(tmp_path) if p.startswith(".")) == []
