"""griffe extension: slung's docstrings cite other objects with Sphinx roles (:class:`Runner`,
:func:`~slung.scenarios.get`), which is what numpydoc and ``help()`` readers expect. Markdown has no such
roles, so mkdocstrings would print them literally. This extension rewrites each role, before the docstring
is parsed, into the object's name as code wrapped in an optional cross-reference: a link where the target is
on the site, plain code where it is not (so an object left out of the API page is no error).

Rules, as Sphinx reads them: ``:role:`a.b.C``` shows ``a.b.C``; ``:role:`~a.b.C``` shows ``C``;
``:role:`text <a.b.C>``` shows ``text``. A target without a dot is looked up from the docstring's module
(``slung.register_allocation`` for :func:`register_allocation` in ``slung/__init__.py``).
"""

from __future__ import annotations

import html
import re

from griffe import Extension

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|attr|mod|data|obj|exc|const|type):`([^`]+)`")


def _replace(match: re.Match, module: str) -> str:
    body = match.group(1).strip()
    m = re.fullmatch(r"(.*?)\s*<([^>]+)>", body)
    if m:
        shown, target = m.group(1), m.group(2)
    else:
        target = body.lstrip("~")
        shown = target.rsplit(".", 1)[-1] if body.startswith("~") else target
    target = target.lstrip(".").removesuffix("()")
    if "." not in target and module:
        target = f"{module}.{target}"
    return (f'<autoref identifier="{html.escape(target, quote=True)}" optional>'
            f"<code>{html.escape(shown)}</code></autoref>")


LITERAL = re.compile(r"(?<=\S)::[ \t]*$", re.M)
DOUBLE = re.compile(r"``([^`]+)``")


def rewrite(text: str, module: str = "") -> str:
    """The docstring ``text`` in Markdown: every Sphinx cross-reference role turned into an optional autoref,
    reST's ``text::`` before a literal block into ``text:``, and reST's double-backquoted literals into
    Markdown code."""
    text = ROLE.sub(lambda m: _replace(m, module), text)
    text = LITERAL.sub(":", text)
    return DOUBLE.sub(r"`\1`", text)


class SphinxRoles(Extension):
    """Rewrite Sphinx roles in every docstring griffe loads (see the module docstring)."""

    def on_instance(self, *, obj, **kwargs) -> None:  # noqa: D102
        doc = getattr(obj, "docstring", None)
        if doc is None or not doc.value:
            return
        try:
            module = obj.module.path
        except Exception:  # an object without a module (should not happen for slung's own)
            module = ""
        doc.value = rewrite(doc.value, module)
