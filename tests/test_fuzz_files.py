"""Fuzzing the file readers with hypothesis: whatever bytes a `.pts`, `.asf`
or model file holds, reading it either gives a well-formed result or raises `ValueError`
naming the file; nothing else escapes (no IndexError, UnicodeDecodeError, BadZipFile, ...).
"""

import os

import jax
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxshape import data, io, models

FUZZ = settings(max_examples=150, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])

PTS = "version: 1\nn_points: 3\n{\n1.5 2\n3 4.25\n-5 6e1\n}\n"
ASF = "# comment\n\n2\n\n0 0 0.1 0.2 0 1 1\n0 0 0.3 0.4 1 0 0\n\nhost.jpg\n"
TOKENS = ["version:", "n_points:", "{", "}", "1", "-2.5", "nan", "inf", "1e400", " ", "\n",
          "#", "x", "\t", "\r\n", "0", "3", "\x00", "é", "\ufeff"]


def mutated(seed: str):
    """Text made from `seed` by deleting, duplicating or replacing pieces, or from scratch."""
    pieces = st.lists(st.sampled_from(TOKENS), max_size=40).map("".join)
    edits = st.tuples(st.integers(0, len(seed)), st.integers(0, 12), pieces)

    def apply(edit_list):
        text = seed
        for at, length, insert in edit_list:
            text = text[:at] + insert + text[at + length:]
        return text

    return st.one_of(st.lists(edits, min_size=1, max_size=4).map(apply), pieces, st.text())


def read_or_reject(reader, path, **kw):
    """Call `reader`; return its result, or None when it raised ValueError naming the file."""
    try:
        return reader(path, **kw)
    except ValueError as exc:
        assert str(path) in str(exc), exc
        return None


@FUZZ
@given(st.one_of(mutated(PTS), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_pts_reader_never_fails_unclearly(tmp_path, text):
    path = tmp_path / "fuzz.pts"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    points = read_or_reject(io.read_pts, path)
    if points is not None:
        assert points.ndim == 2 and points.shape[1] == 2 and np.all(np.isfinite(points))


@FUZZ
@given(st.one_of(mutated(ASF), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
def test_asf_reader_never_fails_unclearly(tmp_path, text):
    path = tmp_path / "fuzz.asf"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    shape = read_or_reject(io.read_asf, path, image_size=(640, 480))
    if shape is not None:
        pts = np.asarray(shape.points)
        assert pts.ndim == 2 and pts.shape[1] == 2 and np.all(np.isfinite(pts))


LAMP = np.asarray(data.lamp10(jax.random.key(5), n_examples=20).shapes)
MODEL = models.PDM.fit(LAMP, 0.95)


def _model_bytes(folder) -> bytes:
    path = os.path.join(folder, "model.npz")
    io.save(path, MODEL)
    with open(path, "rb") as f:
        return f.read()


def _same_model(other) -> bool:
    if type(other) is not type(MODEL):
        return False
    return all(np.array_equal(a, b) for a, b in
               zip(jax.tree.leaves(MODEL), jax.tree.leaves(other)))


@settings(max_examples=60, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_truncated_or_corrupted_model_file_is_rejected_or_intact(tmp_path, draw):
    """Any truncation is rejected; a flipped byte is rejected or (in zip fields nobody reads,
    such as a timestamp) leaves the model exactly as saved: never a silently different one."""
    blob = _model_bytes(tmp_path)
    mode = draw.draw(st.sampled_from(["truncate", "flip", "splice"]))
    if mode == "truncate":
        bad = blob[: draw.draw(st.integers(0, len(blob) - 1))]
    elif mode == "flip":
        at = draw.draw(st.integers(0, len(blob) - 1))
        bad = blob[:at] + bytes([blob[at] ^ draw.draw(st.integers(1, 255))]) + blob[at + 1:]
    else:
        at = draw.draw(st.integers(0, len(blob)))
        bad = blob[:at] + draw.draw(st.binary(min_size=1, max_size=64)) + blob[at:]
    path = tmp_path / "bad.npz"
    path.write_bytes(bad)
    loaded = read_or_reject(io.load, path)
    if mode == "truncate":
        assert loaded is None
    elif loaded is not None:
        assert _same_model(loaded)


def test_every_flipped_byte_of_the_zip_directory_is_caught_and_closes_the_file(tmp_path):
    """The zip's central directory is where np.load used to leave its file open on a damaged
    archive (a ResourceWarning, an error in this suite): flip each of its bytes in turn."""
    import gc

    blob = _model_bytes(tmp_path)
    directory = blob.find(b"PK\x01\x02")  # the first central-directory record
    assert 0 < directory < len(blob)
    path = tmp_path / "bad.npz"
    for at in range(directory, len(blob)):
        path.write_bytes(blob[:at] + bytes([blob[at] ^ 0x5A]) + blob[at + 1:])
        loaded = read_or_reject(io.load, path)
        assert loaded is None or _same_model(loaded)
    gc.collect()  # an unclosed file would be reported here
