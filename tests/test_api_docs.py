"""Every public function and class has a docstring of its own, and documents every public argument.

As python-control's ``docstrings_test.py`` does, the arguments come from the signature (a class's from its
constructor, a NamedTuple's or dataclass's from its fields) and must each be documented. An argument counts
as documented when the docstring names it in a numpydoc ``Parameters``, ``Other Parameters``, ``Attributes``
or ``Keyword Arguments`` section (``a, b : type`` documents both), or names it in code (```name```) in its
text; a pydantic model's field is documented by its ``Field(description=...)``, or, for a section of the
configuration, by the section model's own docstring. The text that Python generates for a NamedTuple
(``Name(field, ...)``), a dataclass (``Name(field: type, ...)``) or a pydantic model is not documentation.

``KNOWN_GAPS`` lists the arguments that are still undocumented; it is empty, and may only shrink: a gap that
is closed must leave the list (the test says so), and nothing rendered on the API page may be in it.
"""

import importlib
import inspect
import re
from pathlib import Path

import slung

MODULES = ["slung", "slung.dynamics", "slung.control", "slung.certify", "slung.allocation", "slung.allocation_qp",
           "slung.reference", "slung.scenarios", "slung.world", "slung.sweep", "slung.export", "slung.video",
           "slung.replay", "slung.plotting"]
SECTION = re.compile(r"^(Parameters|Other Parameters|Attributes|Keyword Arguments)\n-+\n(.*?)(?=^\S[^\n]*\n-{3,}\n|\Z)",
                     re.S | re.M)
API_PAGE = Path(__file__).resolve().parents[1] / "docs" / "reference" / "api.md"

# Arguments still undocumented (object: arguments): empty, and it may only shrink. A new public object
# documents its arguments; this is not the place to excuse one.
KNOWN_GAPS: dict[str, list[str]] = {}


def _public():
    seen = set()
    for modname in MODULES:
        mod = importlib.import_module(modname)
        names = getattr(mod, "__all__", None) or [n for n in dir(mod) if not n.startswith("_")]
        for name in names:
            obj = getattr(mod, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)):
                continue
            if not getattr(obj, "__module__", "").startswith("slung"):
                continue
            key = f"{modname}.{name}"
            if key not in seen:
                seen.add(key)
                yield key, obj


def _generated(obj, doc: str) -> bool:
    """Whether ``doc`` is the text Python or pydantic writes for a class that has none of its own."""
    if not inspect.isclass(obj):
        return False
    if re.fullmatch(rf"{re.escape(obj.__name__)}\(.*\)", doc.strip(), re.S):  # NamedTuple, dataclass
        return True
    return doc.startswith("!!! abstract \"Usage Documentation\"") or doc.startswith("Usage docs:")


def _own_doc(obj) -> str:
    """The object's own docstring (not inherited from a base class)."""
    doc = obj.__dict__.get("__doc__") if inspect.isclass(obj) else obj.__doc__
    return inspect.cleandoc(doc) if isinstance(doc, str) else ""


def _arguments(obj) -> list[str]:
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return []
    return [p.name for p in sig.parameters.values()
            if p.name not in ("self", "cls") and not p.name.startswith("_")
            and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]


def _documented(obj, doc: str, names: list[str]) -> set[str]:
    have = set()
    for sec in SECTION.finditer(doc):
        for line in sec.group(2).splitlines():
            if line and not line[0].isspace():
                for n in line.split(" : ")[0].split(","):
                    have.add(n.strip().lstrip("*"))
    have |= {n for n in names if re.search(rf"`{{1,2}}\*{{0,2}}{re.escape(n)}\b", doc)}
    fields = getattr(obj, "model_fields", None)
    if fields:
        from pydantic import BaseModel

        for n, f in fields.items():
            sub = f.annotation if isinstance(f.annotation, type) else None
            if f.description or (sub is not None and issubclass(sub, BaseModel) and _own_doc(sub)):
                have.add(n)
    return have


def _missing() -> dict[str, list[str]]:
    out = {}
    for name, obj in _public():
        doc = _own_doc(obj)
        if _generated(obj, doc):
            doc = ""
        names = _arguments(obj)
        gaps = [n for n in names if n not in _documented(obj, doc, names)]
        if gaps:
            out[name] = gaps
    return out


def test_public_api_is_documented():
    """Every public function and class has a docstring of its own; a generated one does not count."""
    missing = [name for name, obj in _public() if not _own_doc(obj) or _generated(obj, _own_doc(obj))]
    assert not missing, f"undocumented: {missing}"


def test_generated_namedtuple_docstring_is_not_documentation():
    """The check above would catch a NamedTuple without a docstring of its own (the ``Name(a, b)`` text)."""
    from typing import NamedTuple

    class Bare(NamedTuple):
        a: float
        b: float

    assert _generated(Bare, _own_doc(Bare))
    assert _documented(Bare, "", _arguments(Bare)) == set()  # its fields are not documented by that text


def test_every_public_argument_is_documented():
    missing = _missing()
    new = {k: [n for n in v if n not in KNOWN_GAPS.get(k, [])] for k, v in missing.items()}
    new = {k: v for k, v in new.items() if v}
    assert not new, f"arguments without documentation: {new}"
    closed = {k: [n for n in v if n not in missing.get(k, [])] for k, v in KNOWN_GAPS.items()}
    closed = {k: v for k, v in closed.items() if v}
    assert not closed, f"documented now, remove from KNOWN_GAPS: {closed}"


def test_api_page_objects_have_no_gaps():
    """What the site renders is complete: no object on the API page may be in KNOWN_GAPS."""
    shown = set(re.findall(r"^::: (\S+)", API_PAGE.read_text(), re.M))
    assert "slung.Runner" in shown and "slung.scenarios.get" in shown
    assert not shown & set(KNOWN_GAPS), shown & set(KNOWN_GAPS)
    missing = _missing()
    assert not {k: v for k, v in missing.items() if k in shown}
