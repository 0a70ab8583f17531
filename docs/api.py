"""Build the API reference from the docstrings: one Markdown page per public package.

    python docs/api.py [--out DIR] [--check]

The pages are `jaxshape` itself, each subpackage it lists (`jaxshape._SUBPACKAGES`), and any
public package those export (`jaxshape.models.pivots`). A page holds the package's docstring
and, for every public name, its qualified name, its signature and its docstring; a class also
gets the public methods and properties defined in jaxshape (never those of equinox or
`object`). A package's public names are its `__all__`, kept in that order, or else every name
it binds without a leading underscore, sorted: its constants, and the functions and classes
defined in it or re-exported explicitly (`from ._x import y as y`), so a helper it imports
for its own use is not its API; `internal` modules are never documented. The output is
deterministic: the same sources give the same bytes.

`--check` builds into a temporary folder and exits with status 1 after listing every problem,
one line each as `module.name: what is wrong`:

- a name in `__all__` that the package does not define,
- a public function or class without a docstring (a dataclass's or named tuple's generated
  `Name(field, ...)` line does not count),
- a reference in backticks to a dotted name that starts with `jaxshape.`, anywhere in a
  docstring the reference shows, that does not resolve by import and attribute look-up (what
  follows a `(` is ignored, so `jaxshape.io.load(path)` names `jaxshape.io.load`),
- a package that cannot be imported.

Only the standard library and jaxshape itself are needed.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import inspect
import os
import re
import sys
import tempfile
import types
from collections.abc import Iterable, Iterator

ROOT = "jaxshape"
DEFAULT_OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "api")
MAX_REPR = 80  # a constant's value is shown when its repr is one line this long at most
MAX_DEFAULT = 60  # likewise a default value in a signature
LINE = 96  # a longer signature is shown one parameter a line

_BACKTICKS = re.compile(r"`([^`\n]+)`")
_DOTTED = re.compile(rf"{ROOT}(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")
_MEMBER_KINDS = (types.FunctionType, classmethod, staticmethod, property)


# ------------------------------------------------------------------------ public names


def _is_jaxshape(obj) -> bool:
    module = getattr(obj, "__module__", None)
    return isinstance(module, str) and (module == ROOT or module.startswith(ROOT + "."))


def _reexports(module: types.ModuleType) -> set[str]:
    """The names `module`'s source re-exports explicitly: `from ._x import y as y`."""
    path = getattr(module, "__file__", None)
    if not path or not path.endswith(".py"):
        return set()
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read(), path)
    return {a.asname for node in tree.body if isinstance(node, ast.ImportFrom)
            for a in node.names if a.asname is not None and a.asname == a.name}


def _is_public_binding(module: types.ModuleType, name: str, obj, reexports: set[str]) -> bool:
    if name.startswith("_") or name == "internal":
        return False
    if inspect.ismodule(obj):  # a public package it exports, never an imported library
        return obj.__name__ == f"{module.__name__}.{name}"
    if type(obj).__module__ == "__future__":  # `from __future__ import annotations`
        return False
    if inspect.isclass(obj) or callable(obj):  # defined here, or re-exported on purpose
        if not _is_jaxshape(obj):
            return False
        home = module.__name__
        return obj.__module__ == home or obj.__module__.startswith(home + ".") \
            or name in reexports
    return True  # a constant: numbers, strings, tuples and dicts carry no module


def public_names(module: types.ModuleType) -> list[str]:
    """The names `module` documents: `__all__` in its order; for a lazy package, the
    subpackages it lists (`_SUBPACKAGES`) in that order; else its public bindings, sorted."""
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    names = module.__dict__.get("_SUBPACKAGES")
    if names is not None:
        return list(names)
    reexports = _reexports(module)
    return sorted(n for n, obj in vars(module).items()
                  if _is_public_binding(module, n, obj, reexports))


# ------------------------------------------------------------------------ formatting


class _Raw:
    """An annotation shown as written: `x: Float[Array, 'N d']`, not `x: "Float[...]"`."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _annotation(ann):
    if ann is inspect.Parameter.empty:
        return ann
    if isinstance(ann, str):
        return _Raw(ann)
    forward = getattr(ann, "__forward_arg__", None)  # typing.ForwardRef
    if isinstance(forward, str):
        return _Raw(forward)
    return ann


def _default(value):
    """A default value as a short one-line repr: a long or multi-line one (a module, an
    array) becomes `TypeName(...)`."""
    if value is inspect.Parameter.empty:
        return value
    try:
        text = _ADDRESS.sub("", repr(value))
    except Exception:  # a repr that fails is shown by its type
        text = None
    if text is None or "\n" in text or len(text) > MAX_DEFAULT:
        text = f"{type(value).__qualname__}(...)"
    return _Raw(text)


def _parameters(params: list[inspect.Parameter]) -> list[str]:
    """Each parameter as `str(Parameter)` gives it, with the `/` and `*` markers between them
    where `str(Signature)` puts them."""
    out, positional_only, bare_star = [], False, True
    for p in params:
        if p.kind is p.POSITIONAL_ONLY:
            positional_only = True
        elif positional_only:
            out.append("/")
            positional_only = False
        if p.kind is p.VAR_POSITIONAL:
            bare_star = False
        elif p.kind is p.KEYWORD_ONLY and bare_star:
            out.append("*")
            bare_star = False
        out.append(str(p))
    if positional_only:
        out.append("/")
    return out


def _signature(obj, *, drop_first: bool = False, head: str = "") -> str | None:
    """`(a, b: int = 1) -> T` with string annotations unquoted and long defaults shortened,
    one parameter a line when `head` and it would pass `LINE` characters; None where Python
    cannot tell (some builtins, some callables)."""
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    params = list(sig.parameters.values())
    if drop_first and params:
        params = params[1:]
    params = [p.replace(annotation=_annotation(p.annotation), default=_default(p.default))
              for p in params]
    ret = _annotation(sig.return_annotation)
    ret = "" if ret is inspect.Signature.empty else f" -> {inspect.formatannotation(ret)}"
    parts = _parameters(params)
    line = f"({', '.join(parts)}){ret}"
    if len(head) + len(line) <= LINE or not parts:
        return line
    return "(\n" + "".join(f"    {p},\n" for p in parts) + f"){ret}"


def _stable_repr(value) -> str:
    """`repr`, with sets and frozensets in sorted order (their own order changes between
    runs when they hold strings)."""
    if isinstance(value, (set, frozenset)):
        items = ", ".join(sorted(_stable_repr(v) for v in value))
        if type(value) is set:
            return "{" + items + "}" if items else "set()"
        return f"{type(value).__name__}({{{items}}})" if items else f"{type(value).__name__}()"
    if isinstance(value, dict) and type(value) is dict:
        return "{" + ", ".join(f"{_stable_repr(k)}: {_stable_repr(v)}"
                               for k, v in value.items()) + "}"
    if isinstance(value, list) and type(value) is list:
        return "[" + ", ".join(_stable_repr(v) for v in value) + "]"
    if isinstance(value, tuple) and type(value) is tuple:
        inner = ", ".join(_stable_repr(v) for v in value)
        return f"({inner},)" if len(value) == 1 else f"({inner})"
    return repr(value)


def _type_name(value) -> str:
    cls = type(value)
    if cls.__module__ == "builtins":
        return cls.__qualname__
    return f"{cls.__module__}.{cls.__qualname__}"


def _value_line(name: str, value) -> str:
    try:
        text = _stable_repr(value)
    except Exception:  # a repr that fails is shown as its type
        text = None
    if text is not None and len(text) <= MAX_REPR and "\n" not in text \
            and not _ADDRESS.search(text):
        return f"{name} = {text}"
    size = f"  # {len(value)} items" if isinstance(value, (tuple, list, dict, set, frozenset)) \
        else ""
    return f"{name}: {_type_name(value)}{size}"


def _own_doc(obj) -> str | None:
    """The docstring written for `obj` (cleaned), or None. A class's docstring must be its
    own (not a base class's) and not the `Name(field, ...)` line a dataclass or named tuple
    generates."""
    if inspect.isclass(obj):
        doc = obj.__dict__.get("__doc__")
        if not isinstance(doc, str) or not doc.strip():
            return None
        generated = (dataclasses.is_dataclass(obj) or hasattr(obj, "_fields")) \
            and "\n" not in doc.strip() and doc.strip().startswith(obj.__name__ + "(")
        return None if generated else inspect.cleandoc(doc)
    doc = inspect.getdoc(obj)
    return doc if doc and doc.strip() else None


def _summary(doc: str | None) -> str:
    """The first paragraph of a docstring, on one line."""
    if not doc:
        return ""
    return " ".join(doc.strip().split("\n\n")[0].split())


# ------------------------------------------------------------------------ resolving


def resolve(dotted: str) -> str | None:
    """None when `dotted` (`jaxshape.a.b`) resolves by import and attribute look-up, else
    why not."""
    parts = dotted.split(".")
    try:
        obj = importlib.import_module(parts[0])
    except Exception as e:
        return f"{parts[0]} cannot be imported ({type(e).__name__}: {e})"
    for i in range(1, len(parts)):
        here, part = ".".join(parts[:i]), parts[i]
        target = f"{here}.{part}"
        try:
            obj = getattr(obj, part)
            continue
        except AttributeError:
            pass
        except Exception as e:  # a lazy subpackage that fails to import
            return f"{target} cannot be imported ({type(e).__name__}: {e})"
        if inspect.ismodule(obj):
            try:
                obj = importlib.import_module(target)
                continue
            except ModuleNotFoundError as e:
                if e.name != target:
                    return f"{target} cannot be imported ({type(e).__name__}: {e})"
            except Exception as e:
                return f"{target} cannot be imported ({type(e).__name__}: {e})"
        if inspect.isclass(obj) and _is_field(obj, part):
            return None if i == len(parts) - 1 else f"{target} is a field, not documented"
        return f"{here} has no attribute {part!r}"
    return None


def _is_field(cls: type, name: str) -> bool:
    """A dataclass field or annotated attribute without a class-level default."""
    if dataclasses.is_dataclass(cls) and name in {f.name for f in dataclasses.fields(cls)}:
        return True
    return any(name in vars(c).get("__annotations__", {}) for c in cls.__mro__)


def references(doc: str | None) -> Iterator[str]:
    """The `jaxshape.a.b` names `doc` refers to in backticks, in order, without repeats."""
    seen = set()
    for match in _BACKTICKS.finditer(doc or ""):
        text = match.group(1).strip().split("(", 1)[0].strip()
        name = _DOTTED.match(text)
        if name and name.group(0) not in seen:
            seen.add(name.group(0))
            yield name.group(0)


def _reference_problems(where: str, doc: str | None) -> list[str]:
    problems = []
    for ref in references(doc):
        why = resolve(ref)
        if why is not None:
            problems.append(f"{where}: `{ref}` does not resolve ({why})")
    return problems


# ------------------------------------------------------------------------ one package


@dataclasses.dataclass
class Member:
    name: str  # qualified: jaxshape.models.PDM.fit
    kind: str  # "method", "classmethod", "staticmethod", "property"
    signature: str | None
    doc: str | None
    inherited_from: str | None  # qualified name of the jaxshape class that defines it


@dataclasses.dataclass
class Entry:
    name: str  # qualified: jaxshape.models.PDM
    kind: str  # "module", "class", "function", "constant"
    line: str | None  # the code line: `procrustes(shapes, ...)`, `class PDM(...)`, `X = 1`
    doc: str | None
    members: list[Member] = dataclasses.field(default_factory=list)
    defined_as: str | None = None  # a class's own module and name: jaxshape.models._pdm.PDM


@dataclasses.dataclass
class Page:
    module: str
    doc: str | None
    entries: list[Entry]
    problems: list[str]
    subpackages: list[str]  # public packages it exports, each with a page of its own


def _members(cls: type, qualname: str) -> list[Member]:
    """The public methods and properties of `cls` that jaxshape classes define (the class
    first, then its jaxshape bases in method resolution order), each once."""
    out, seen = [], set()
    for owner in cls.__mro__:
        if not _is_jaxshape(owner):
            continue
        for name, raw in vars(owner).items():
            if name in seen or not isinstance(raw, _MEMBER_KINDS):
                continue
            if name.startswith("_") and name != "__call__":
                continue
            seen.add(name)
            if isinstance(raw, property):
                kind, func = "property", raw.fget
                sig = None
                ret = _signature(func, drop_first=True) if func is not None else None
                if ret and " -> " in ret:
                    sig = ": " + ret.split(" -> ", 1)[1]
            elif isinstance(raw, classmethod):
                kind, func = "classmethod", raw.__func__
                sig = _signature(func, drop_first=True, head=name)
            elif isinstance(raw, staticmethod):
                kind, func = "staticmethod", raw.__func__
                sig = _signature(func, head=name)
            else:
                kind, func = "method", raw
                sig = _signature(func, drop_first=True, head=name)
            doc = inspect.getdoc(getattr(cls, name)) if kind != "property" \
                else inspect.getdoc(raw)
            base = None if owner is cls else f"{owner.__module__}.{owner.__qualname__}"
            out.append(Member(f"{qualname}.{name}", kind, sig, doc or None, base))
    return out


def _entry(module_name: str, name: str, obj) -> Entry:
    qualname = f"{module_name}.{name}"
    if inspect.ismodule(obj):
        return Entry(qualname, "module", None, inspect.getdoc(obj))
    if inspect.isclass(obj):
        sig = _signature(obj, head=f"class {name}")
        if sig is not None and sig.endswith(" -> None"):
            sig = sig[: -len(" -> None")]
        return Entry(qualname, "class", f"class {name}{sig or ''}", _own_doc(obj),
                     _members(obj, qualname), f"{obj.__module__}.{obj.__qualname__}")
    if callable(obj):
        sig = _signature(obj, head=name)
        return Entry(qualname, "function", f"{name}{sig if sig is not None else '(...)'}",
                     _own_doc(obj))
    return Entry(qualname, "constant", _value_line(name, obj), None)


def check_module(module: types.ModuleType, name: str | None = None) -> Page:
    """Read one package: its entries and its problems (see the module docstring). `name` is
    the qualified name to report under (default `module.__name__`)."""
    name = name or module.__name__
    doc = inspect.getdoc(module) if module.__doc__ else None
    problems = _reference_problems(name, doc)
    entries, subpackages = [], []
    has_all = getattr(module, "__all__", None) is not None
    for attr in public_names(module):
        try:
            obj = getattr(module, attr)
        except AttributeError:
            what = "listed in __all__ but not defined" if has_all else "not defined"
            problems.append(f"{name}.{attr}: {what}")
            continue
        except Exception as e:  # a lazy subpackage that fails to import
            problems.append(f"{name}.{attr}: cannot be imported ({type(e).__name__}: {e})")
            continue
        entry = _entry(name, attr, obj)
        entries.append(entry)
        if entry.kind == "module":
            subpackages.append(obj.__name__)
        elif entry.kind in ("class", "function") and entry.doc is None:
            problems.append(f"{entry.name}: {entry.kind} has no docstring")
        if entry.kind != "module":  # a subpackage's docstring is checked on its own page
            problems += _reference_problems(entry.name, entry.doc)
        for member in entry.members:
            if member.inherited_from is None:
                problems += _reference_problems(member.name, member.doc)
    return Page(name, doc, entries, problems, subpackages)


def _public_classes(pages: list[Page]) -> dict[str, str]:
    """Where each documented class is defined -> its documented name (the first)."""
    out = {}
    for page in pages:
        for e in page.entries:
            if e.defined_as is not None:
                out.setdefault(e.defined_as, e.name)
    return out


def _inherited_problems(pages: list[Page]) -> list[str]:
    """Problems in the docstrings of members a documented class inherits from a base that is
    not documented itself (a private base class), reported once under the first class."""
    documented = _public_classes(pages)
    problems, seen = [], set()
    for page in pages:
        for entry in page.entries:
            for m in entry.members:
                if m.inherited_from is None or m.inherited_from in documented:
                    continue
                origin = f"{m.inherited_from}.{m.name.rsplit('.', 1)[1]}"
                if origin in seen:
                    continue
                seen.add(origin)
                problems += _reference_problems(m.name, m.doc)
    return problems


def collect() -> tuple[list[Page], list[str]]:
    """Read every page (jaxshape, its subpackages, the packages they export, depth first in
    the order listed) and the problems found."""
    pages, problems, done = [], [], set()

    def visit(module_name: str):
        if module_name in done:
            return
        done.add(module_name)
        try:
            module = importlib.import_module(module_name)
        except Exception as e:
            problems.append(f"{module_name}: cannot be imported ({type(e).__name__}: {e})")
            return
        page = check_module(module)
        pages.append(page)
        problems.extend(page.problems)
        for sub in page.subpackages:
            visit(sub)

    visit(ROOT)
    problems += _inherited_problems(pages)
    return pages, list(dict.fromkeys(problems))


# ------------------------------------------------------------------------ Markdown


def _anchor(name: str) -> str:
    return name.replace(".", "-").lower()


def _link_references(doc: str, targets: dict[str, str], here: str) -> str:
    """Backticked references to documented names become links to their entries."""

    def link(match):
        text = match.group(1)
        name = _DOTTED.match(text.strip().split("(", 1)[0].strip())
        href = targets.get(name.group(0)) if name else None
        if href is None:
            return match.group(0)
        if href.startswith(here + "#"):
            href = href[len(here):]
        return f"[`{text}`]({href})"

    out, fence = [], False
    for line in doc.split("\n"):  # code blocks are left as they are
        if line.lstrip().startswith("```"):
            fence = not fence
        out.append(line if fence or line.startswith("    ") else _BACKTICKS.sub(link, line))
    return "\n".join(out)


def _code(line: str) -> list[str]:
    return ["```python", line, "```", ""]


def _render_page(page: Page, targets: dict[str, str], classes: dict[str, str]) -> str:
    here = page_file(page.module)
    out = [f"# `{page.module}`", ""]
    if page.doc:
        out += [_link_references(page.doc, targets, here), ""]
    if page.entries:
        out += ["## Contents", ""]
        for e in page.entries:
            summary = _summary(e.doc)
            target = page_file(e.name) if e.kind == "module" else f"#{_anchor(e.name)}"
            out.append(f"- [`{e.name.rsplit('.', 1)[1]}`]({target})"
                       + (f": {summary}" if summary else ""))
        out.append("")
    for e in page.entries:
        if e.kind == "module":  # documented on its own page, linked from the contents
            continue
        out += [f'<a id="{_anchor(e.name)}"></a>', "", f"## `{e.name}`", ""]
        out += _code(e.line)
        if e.doc:
            out += [_link_references(e.doc, targets, here), ""]
        for m in e.members:
            short = m.name.rsplit(".", 1)[1]
            out += [f'<a id="{_anchor(m.name)}"></a>', "", f"### `{m.name}`", ""]
            if m.kind == "property":
                out += _code(f"property {short}{m.signature or ''}")
            else:
                prefix = "" if m.kind == "method" else f"@{m.kind}\n"
                out += _code(f"{prefix}{short}{m.signature if m.signature else '(...)'}")
            if m.inherited_from:
                base = classes.get(m.inherited_from, m.inherited_from)
                out += [f"Inherited from `{base}`.", ""]
            if m.doc:
                out += [_link_references(m.doc, targets, here), ""]
    return "\n".join(out).rstrip("\n") + "\n"


def _render_index(pages: list[Page]) -> str:
    out = ["# API reference", "",
           "Generated from the docstrings by `python docs/api.py`; one page per package.", ""]
    for page in pages:
        summary = _summary(page.doc)
        out.append(f"- [`{page.module}`]({page_file(page.module)})"
                   + (f": {summary}" if summary else ""))
    return "\n".join(out) + "\n"


def page_file(module_name: str) -> str:
    """The file name of a package's page: `jaxshape.models.md`."""
    return f"{module_name}.md"


def build(out: str | os.PathLike = DEFAULT_OUT) -> list[str]:
    """Write the reference into `out` (created if missing; a `jaxshape.*.md` page from an
    earlier build that is no longer produced is removed) and return the problems found."""
    pages, problems = collect()
    targets = {}  # documented name -> its link
    for page in pages:
        here = page_file(page.module)
        for e in page.entries:
            if e.kind != "module":
                targets.setdefault(e.name, f"{here}#{_anchor(e.name)}")
                for m in e.members:
                    targets.setdefault(m.name, f"{here}#{_anchor(m.name)}")
        targets[page.module] = here
    classes = _public_classes(pages)
    os.makedirs(out, exist_ok=True)
    files = {page_file(p.module): _render_page(p, targets, classes) for p in pages}
    files["index.md"] = _render_index(pages)
    for stale in sorted(set(os.listdir(out)) - set(files)):  # only pages this writes
        if stale.startswith(ROOT + ".") and stale.endswith(".md"):
            os.remove(os.path.join(out, stale))
    for file, text in files.items():
        with open(os.path.join(out, file), "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
    return problems


def check() -> list[str]:
    """Build into a temporary folder and return every problem."""
    with tempfile.TemporaryDirectory(prefix="jaxshape-api-") as tmp:
        return build(tmp)


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=DEFAULT_OUT,
                        help="folder for the pages (default: docs/api/ beside this file)")
    parser.add_argument("--check", action="store_true",
                        help="build into a temporary folder; list every problem and exit 1 "
                             "if there is any")
    args = parser.parse_args(None if argv is None else list(argv))
    if args.check:
        problems = check()
        for p in problems:
            print(p)
        if problems:
            print(f"{len(problems)} problem(s) in the API reference", file=sys.stderr)
            return 1
        print("the API reference builds with no problem")
        return 0
    problems = build(args.out)
    n = len([f for f in os.listdir(args.out) if f.endswith(".md")])
    print(f"wrote {n} pages to {args.out}")
    for p in problems:
        print(f"warning: {p}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
