"""The API reference (`docs/api.py`) builds from the docstrings: a page for every package,
every public name on its package's page, and no problem (a name in `__all__` that is not
defined, a public function or class without a docstring, a backticked `jaxshape.` reference
that does not resolve, a package that does not import). Reads docstrings only: no JAX work."""

import ast
import dataclasses
import importlib
import importlib.util
import pathlib
import sys
import types

import pytest

import jaxshape

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load_generator():
    name = "jaxshape_docs_api"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "api.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # its dataclasses look the module up while it loads
        spec.loader.exec_module(module)
    return sys.modules[name]


api = _load_generator()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("api")
    problems = api.build(out)
    return out, problems


def _pages(out):
    return sorted(p.name for p in out.glob("*.md"))


def test_every_package_has_a_page(reference):
    out, _ = reference
    expected = ["jaxshape"] + [f"jaxshape.{name}" for name in jaxshape._SUBPACKAGES]
    missing = [m for m in expected if not (out / api.page_file(m)).is_file()]
    assert not missing, f"no page for {missing} (pages: {_pages(out)})"
    index = (out / "index.md").read_text()
    assert [m for m in expected if f"]({api.page_file(m)})" not in index] == []


def test_every_public_name_is_on_its_page(reference):
    out, _ = reference
    absent = []
    for file in _pages(out):
        if file == "index.md":
            continue
        module_name = file.removesuffix(".md")
        module = importlib.import_module(module_name)
        text = (out / file).read_text()
        for name in api.public_names(module):
            qualname = f"{module_name}.{name}"
            obj = getattr(module, name, None)
            shown = f"]({api.page_file(qualname)})" if isinstance(obj, types.ModuleType) \
                else f"## `{qualname}`"
            if shown not in text:
                absent.append(qualname)
    assert not absent, absent


def test_public_names_include_every_explicit_reexport():
    """A package without `__all__` documents what its `__init__` re-exports on purpose
    (`from ._x import y as y`): none of those is dropped from the reference."""
    dropped = []
    for sub in jaxshape._SUBPACKAGES:
        module = importlib.import_module(f"jaxshape.{sub}")
        if getattr(module, "__all__", None) is not None or not module.__file__:
            continue
        tree = ast.parse(pathlib.Path(module.__file__).read_text())
        names = {a.asname for node in tree.body if isinstance(node, ast.ImportFrom)
                 for a in node.names if a.asname == a.name}
        dropped += sorted(f"{module.__name__}.{n}" for n in names - set(api.public_names(module)))
    assert not dropped, dropped


def test_the_reference_has_no_problem(reference):
    _, problems = reference
    assert not problems, "\n" + "\n".join(problems)


def test_the_check_catches_a_broken_reference_a_missing_docstring_and_a_missing_name():
    fake = types.ModuleType("fake", "Refers to `jaxshape.geometry.procrustes(shapes)`, which "
                                    "resolves.")

    def documented():
        """See `jaxshape.does_not_exist` and `jaxshape.geometry.Similarity2D.apply()`."""

    def undocumented():
        pass

    @dataclasses.dataclass
    class Undocumented:  # its only docstring is the generated `Undocumented(x: int)`
        x: int

    fake.documented, fake.undocumented, fake.Undocumented = documented, undocumented, \
        Undocumented
    fake.__all__ = ["documented", "undocumented", "Undocumented", "missing"]
    assert api.check_module(fake).problems == [
        "fake.documented: `jaxshape.does_not_exist` does not resolve (jaxshape has no "
        "attribute 'does_not_exist')",
        "fake.undocumented: function has no docstring",
        "fake.Undocumented: class has no docstring",
        "fake.missing: listed in __all__ but not defined",
    ]


def test_references_ignore_what_follows_a_parenthesis_and_non_jaxshape_names():
    doc = ("`jaxshape.io.load(path)[0]`, `jaxshape.io.save()`, `jaxshape --help`, "
           "`np.asarray`, `jaxshape.io.load` again, `jaxshape.io.nope.x` and ``jaxshape.eval``")
    assert list(api.references(doc)) == ["jaxshape.io.load", "jaxshape.io.save",
                                         "jaxshape.io.nope.x", "jaxshape.eval"]
    assert api.resolve("jaxshape.io.load") is None
    assert api.resolve("jaxshape.models.PDM.mean") is None  # a dataclass field
    assert api.resolve("jaxshape.io.nope.x") == "jaxshape.io has no attribute 'nope'"
