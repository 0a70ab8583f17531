"""Saving and loading jaxshape models: one `.npz` archive, no pickle, a JSON header.

The archive holds every array leaf of the model under its `/`-joined field path
(`"mean"`, `"patches/modes"`, ...) and a `__header__` entry, a 0-d unicode array holding

```
{"format": "jaxshape-model", "format_version": 1, "model_type": "PDM",
 "jaxshape_version": "0.1.0",
 "fields": {"mean": {"kind": "array", "dtype": "float32", "shape": [56, 2]},
            "n_sd": {"kind": "static", "value": 3.0},
            "inner": {"kind": "module", "type": "Inner", "fields": {...}},
            "limit": {"kind": "none"}, ...}}
```

Field kinds: `array` (a leaf array), `static` (an `eqx.field(static=True)` value: int, float,
bool, str or None, or tuples of those, as JSON), `module` (a nested Module, by registered
class name), `none`, and for the rarer non-static cases `value` (a Python scalar leaf) and
`tuple` / `list` (a container of any of these). Models are rebuilt with `cls(**fields)`, so
the class's own `__check_init__` invariants check what was read.

Class names resolve through a registry: `register_model_type`, plus every `eqx.Module` class
exported by `jaxshape.models` (and `jaxshape.geometry`, whose poses a model may hold).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import zipfile

import numpy as np

from .._atomic import atomic_write

FORMAT = "jaxshape-model"
FORMAT_VERSION = 1
_HEADER = "__header__"

_REGISTRY: dict[str, type] = {}
_NAMES: dict[type, str] = {}


def register_model_type(cls: type, name: str | None = None) -> type:
    """Let `save` and `load` handle the `eqx.Module` class `cls` (and return it, so it also
    works as a class decorator).

    Classes exported by `jaxshape.models`, `jaxshape.geometry` and `jaxshape.track` (the
    dynamics) are registered automatically; register your own model classes, and any
    Module class nested inside a model, before saving or loading.

    **Arguments:**
    - `cls`: an `eqx.Module` subclass.
    - `name`: the name written in files; default `cls.__name__`. Registering a different
      class under a name already taken raises `ValueError` (re-registering a class redefined
      in the same module and under the same qualified name, as a notebook does, replaces it).

    **Returns:** `cls`.
    """
    import equinox as eqx

    if not (isinstance(cls, type) and issubclass(cls, eqx.Module)):
        raise ValueError(f"cls: expected an eqx.Module subclass, got {cls!r}")
    name = cls.__name__ if name is None else name
    existing = _REGISTRY.get(name)
    if existing is not None and existing is not cls:
        if (existing.__module__, existing.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(
                f"name: model type {name!r} is already registered for "
                f"{existing.__module__}.{existing.__qualname__}; pass another name= for "
                f"{cls.__module__}.{cls.__qualname__}"
            )
    _REGISTRY[name] = cls
    _NAMES[cls] = name
    return cls


def _register_builtin_models() -> None:
    """Register every `eqx.Module` class the model, geometry and tracking packages export
    (their `__all__` or public names): the built-in models, the poses a model may hold, the
    dynamics. An explicit registration of the same name wins over the automatic one."""
    import equinox as eqx

    from .. import geometry, models, track

    for module in (models, geometry, track):
        names = getattr(module, "__all__", None) or [n for n in dir(module) if n[:1] != "_"]
        for attr in names:
            obj = getattr(module, attr, None)
            if isinstance(obj, type) and issubclass(obj, eqx.Module) and obj not in _NAMES:
                if obj.__name__ not in _REGISTRY:
                    _REGISTRY[obj.__name__] = obj
                    _NAMES[obj] = obj.__name__


def _dotted(path: tuple[str, ...]) -> str:
    return ".".join(path) if path else "<model>"


# ----------------------------------------------------------------------------------- saving


def _encode_static(value, path):
    if value is None or type(value) in (bool, int, str):
        return value
    if isinstance(value, np.generic) and value.dtype.kind in "biuf":
        return _encode_static(value.item(), path)
    if type(value) is float:
        # JSON has no NaN / infinity; tag them (static fields hold no dicts otherwise).
        return value if math.isfinite(value) else {"float": repr(value)}
    if type(value) is tuple:
        return [_encode_static(v, path) for v in value]
    hint = " (a list is not hashable: use a tuple)" if isinstance(value, list) else ""
    raise ValueError(
        f"model: static field {_dotted(path)} holds a {type(value).__name__}{hint}; model files "
        "store static values that are int, float, bool, str, None or tuples of those"
    )


def _describe(value, path, arrays):
    import equinox as eqx
    import jax

    if value is None:
        return {"kind": "none"}
    if isinstance(value, eqx.Module):
        return _describe_module(value, path, arrays)
    if isinstance(value, (jax.Array, np.ndarray, np.generic)):
        try:
            arr = np.asarray(value)
        except Exception as exc:  # tracers, PRNG key arrays, ...
            raise ValueError(
                f"model: field {_dotted(path)} is a {type(value).__name__} that cannot be "
                f"stored as a numpy array ({exc})"
            ) from None
        if arr.dtype.kind not in "biufc":
            raise ValueError(
                f"model: field {_dotted(path)} has dtype {arr.dtype}; model files store bool, "
                "integer, float and complex arrays"
            )
        key = "/".join(path)
        if key == _HEADER:
            raise ValueError(f"model: a field may not be called {_HEADER!r}")
        arrays[key] = arr
        return {"kind": "array", "dtype": arr.dtype.name, "shape": list(arr.shape)}
    if type(value) in (bool, int, float, str):
        return {"kind": "value", "value": _encode_static(value, path)}
    if type(value) in (tuple, list):
        items = [_describe(v, (*path, str(i)), arrays) for i, v in enumerate(value)]
        return {"kind": type(value).__name__, "items": items}
    raise ValueError(
        f"model: field {_dotted(path)} holds a {type(value).__name__}; model files store "
        "arrays, nested Modules, None, Python scalars and tuples / lists of those"
    )


def _describe_module(module, path, arrays):
    cls = type(module)
    if cls not in _NAMES:
        where = f" (at {_dotted(path)})" if path else ""
        raise ValueError(
            f"model: {cls.__module__}.{cls.__qualname__}{where} is not a registered model type; "
            "call jaxshape.io.register_model_type on it first"
        )
    fields = {}
    for f in dataclasses.fields(module):
        if not f.init:  # computed by the class itself; rebuilt by cls(**fields)
            continue
        value = getattr(module, f.name)
        sub = (*path, f.name)
        if value is None:
            fields[f.name] = {"kind": "none"}
        elif f.metadata.get("static", False):
            fields[f.name] = {"kind": "static", "value": _encode_static(value, sub)}
        else:
            fields[f.name] = _describe(value, sub, arrays)
    return {"kind": "module", "type": _NAMES[cls], "fields": fields}


def _write_archive(f, header_json: str, arrays) -> None:
    # What np.savez writes (an uncompressed zip of .npy members), done by hand so that a field
    # called `file` or `allow_pickle` cannot collide with np.savez's own arguments.
    with zipfile.ZipFile(f, mode="w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for key, arr in {_HEADER: np.array(header_json), **arrays}.items():
            with zf.open(key + ".npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(arr), allow_pickle=False)


def save(path: str | os.PathLike, model) -> None:
    """Save a jaxshape model (an `eqx.Module`) to one `.npz` file at exactly `path`.

    Everything is checked before anything is written: `model` must be a Module of a registered
    type (nested Modules too), every static value JSON-storable, and the model must rebuild
    from what would be written (so `load` can read it back). The write is atomic: a failure
    leaves any existing file at `path` untouched.

    **Arguments:**
    - `path`: the file to write (no `.npz` is appended).
    - `model`: the model.

    **Raises:** `ValueError` naming what cannot be stored.
    """
    import equinox as eqx

    if not isinstance(model, eqx.Module):
        raise ValueError(f"model: expected an equinox Module, got {type(model).__name__}")
    _register_builtin_models()
    arrays: dict[str, np.ndarray] = {}
    description = _describe_module(model, (), arrays)
    header = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model_type": description["type"],
        "jaxshape_version": _jaxshape_version(),
        "fields": description["fields"],
    }
    header_json = json.dumps(header, allow_nan=False)
    try:
        fields = json.loads(header_json)["fields"]  # exactly what load will see
        entry = {"kind": "module", "type": description["type"], "fields": fields}
        _build(entry, arrays, set(), (), "<model being saved>")
    except ValueError as exc:
        raise ValueError(f"model: cannot be saved, it would not load back: {exc}") from exc
    with atomic_write(path, "wb") as f:
        _write_archive(f, header_json, arrays)


def _jaxshape_version() -> str:
    import jaxshape

    return str(getattr(jaxshape, "__version__", "unknown"))


# ---------------------------------------------------------------------------------- loading


def _decode_static(value):
    if isinstance(value, list):
        return tuple(_decode_static(v) for v in value)
    if isinstance(value, dict):
        return float(value["float"])
    return value


def _lookup(name, file_path, where):
    cls = _REGISTRY.get(name) if isinstance(name, str) else None
    if cls is None:
        known = ", ".join(sorted(_REGISTRY)) or "none"
        raise ValueError(
            f"{file_path}: unknown model type {name!r}{where}; registered types: {known} "
            "(register your own with jaxshape.io.register_model_type)"
        )
    return cls


def _build(entry, arrays, used, path, file_path):
    import jax.numpy as jnp

    kind = entry["kind"]
    if kind == "none":
        return None
    if kind in ("static", "value"):
        return _decode_static(entry["value"])
    if kind == "array":
        key = "/".join(path)
        if key not in arrays:
            raise ValueError(f"{file_path}: missing array {key!r} (field {_dotted(path)})")
        arr = arrays[key]
        if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "biufc":
            raise ValueError(f"{file_path}: entry {key!r} is not a numeric array")
        want_shape, want_dtype = tuple(entry["shape"]), np.dtype(entry["dtype"])
        if arr.shape != want_shape or arr.dtype != want_dtype:
            raise ValueError(
                f"{file_path}: array {key!r} is {arr.dtype}{list(arr.shape)}, the header says "
                f"{want_dtype}{list(want_shape)}"
            )
        used.add(key)
        return jnp.asarray(arr)
    if kind in ("tuple", "list"):
        items = [
            _build(e, arrays, used, (*path, str(i)), file_path)
            for i, e in enumerate(entry["items"])
        ]
        return tuple(items) if kind == "tuple" else items
    if kind == "module":
        where = f" at field {_dotted(path)}" if path else ""
        cls = _lookup(entry["type"], file_path, where)
        fields = entry["fields"]
        if not isinstance(fields, dict):
            raise TypeError("'fields' is not an object")
        init_fields = [f for f in dataclasses.fields(cls) if f.init]
        names = {f.name for f in init_fields}
        unknown = sorted(set(fields) - names)
        required = {
            f.name
            for f in init_fields
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
        }
        missing = sorted(required - set(fields))
        if unknown or missing:
            problems = []
            if unknown:
                problems.append(f"fields {unknown} that {cls.__name__} does not have")
            if missing:
                problems.append(f"no value for the required fields {missing}")
            raise ValueError(
                f"{file_path}: the file's {entry['type']}{where} has "
                + " and ".join(problems)
                + " (written by another version of the class?)"
            )
        kwargs = {
            name: _build(sub, arrays, used, (*path, name), file_path)
            for name, sub in fields.items()
        }
        try:
            return cls(**kwargs)
        except Exception as exc:
            raise ValueError(
                f"{file_path}: cannot rebuild {entry['type']}{where} from the file: "
                f"{type(exc).__name__}: {exc}"
            ) from exc
    raise ValueError(f"{file_path}: unknown field kind {kind!r} at {_dotted(path)}")


def _read_archive(path):
    """The header string and the arrays of an .npz, or ValueError saying why not."""
    if not zipfile.is_zipfile(path):
        raise ValueError(
            f"{path}: not a jaxshape model file: not an .npz (zip) archive "
            "(another kind of file, or truncated)"
        )
    try:
        # Open the file here, not in np.load: when the archive's directory is damaged, np.load
        # raises after handing the file it opened to NpzFile, and that file is never closed.
        with open(path, "rb") as f, np.load(f, allow_pickle=False) as npz:
            contents = {name: npz[name] for name in npz.files}
    except Exception as exc:  # BadZipFile, CRC errors, truncated members, pickled members
        raise ValueError(f"{path}: damaged model file: {type(exc).__name__}: {exc}") from None
    header = contents.pop(_HEADER, None)
    if header is None:
        raise ValueError(f"{path}: not a jaxshape model file: no {_HEADER!r} entry")
    if not (isinstance(header, np.ndarray) and header.ndim == 0 and header.dtype.kind == "U"):
        raise ValueError(f"{path}: the {_HEADER!r} entry is not a JSON string")
    return str(header[()]), contents


def load(path: str | os.PathLike, expected_type: type | str | None = None):
    """Load a model written by `save`.

    Checks, each failing with a `ValueError` naming the file: that it is an `.npz` archive with
    a JSON header of format `jaxshape-model`, version 1; that the model type (and every nested
    type) is registered and, when asked, the one expected; that the arrays are exactly those
    the header lists, with their shapes and dtypes; and finally the class's own invariants, by
    rebuilding it with `cls(**fields)`.

    **Arguments:**
    - `path`: the file.
    - `expected_type`: `None`, a class (the model must be an instance of it, so an abstract
      base works) or a registered type name (matched exactly).

    **Returns:** the model, its arrays as JAX arrays of their saved dtype (float64 and int64
    become 32-bit unless `jax_enable_x64` is on).

    **Raises:** `FileNotFoundError` when there is no such file; `ValueError` as above.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: no such model file")
    header_json, arrays = _read_archive(path)
    try:
        header = json.loads(header_json)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: the header is not valid JSON ({exc})") from None
    if not isinstance(header, dict):
        raise ValueError(f"{path}: the header is not a JSON object")
    fmt = header.get("format")
    if fmt != FORMAT:
        raise ValueError(f"{path}: not a jaxshape model file (format {fmt!r}, expected {FORMAT!r})")
    version = header.get("format_version")
    if type(version) is int and version > FORMAT_VERSION:
        raise ValueError(
            f"{path}: written by a newer jaxshape (model file format version {version}; this "
            f"jaxshape reads version {FORMAT_VERSION}): upgrade jaxshape to load it"
        )
    if version != FORMAT_VERSION or type(version) is not int:
        raise ValueError(
            f"{path}: unknown model file format version {version!r} (this jaxshape reads "
            f"version {FORMAT_VERSION})"
        )

    _register_builtin_models()
    model_type = header.get("model_type")
    cls = _lookup(model_type, path, "")
    if expected_type is not None:
        if not isinstance(expected_type, (str, type)):
            raise ValueError(
                f"expected_type: expected a class, a type name or None, got {expected_type!r}"
            )
        if isinstance(expected_type, str):
            ok, wanted = model_type == expected_type, repr(expected_type)
        else:
            ok, wanted = issubclass(cls, expected_type), expected_type.__name__
        if not ok:
            raise ValueError(
                f"expected_type: expected {wanted}, got {path} holding a model of type "
                f"{model_type}"
            )

    used: set[str] = set()
    entry = {"kind": "module", "type": model_type, "fields": header.get("fields")}
    try:
        model = _build(entry, arrays, used, (), path)
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"{path}: malformed header: {type(exc).__name__}: {exc}") from None
    extra = sorted(set(arrays) - used)
    if extra:
        raise ValueError(f"{path}: arrays {extra} are not fields of the model (damaged file?)")
    return model
