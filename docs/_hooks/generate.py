"""mkdocs hook: pages generated from the code when the site is built, so they never go stale.

* ``reference/config.md``: every configuration key from the pydantic schema (``slung.Scenario``), with its
  type, unit (from the field's description), default, and bounds. The bounds are what the schema's own
  validators say about an out-of-range value: each numeric key of a valid scenario is set to -1 (and, when
  that passes, to 0), and the one-line ``ConfigError`` message is quoted.
* ``reference/cli.md``: every ``slung`` command from the click group, the lazily loaded ones included.
* the scenario list on ``scenarios.md`` (the marker ``<!-- generated: scenarios -->``).
"""

from __future__ import annotations

import importlib
import typing

from mkdocs.structure.files import File

SCENARIO_MARKER = "<!-- generated: scenarios -->"


# ---- configuration reference -------------------------------------------------------------------

def _submodel(annotation):
    from pydantic import BaseModel

    for a in (annotation, *typing.get_args(annotation)):
        if isinstance(a, type) and issubclass(a, BaseModel):
            return a
    return None


def _is_list(annotation) -> bool:
    return any(typing.get_origin(a) is list for a in (annotation, *typing.get_args(annotation)))


def _type_name(annotation) -> str:
    if typing.get_origin(annotation) is typing.Literal:
        return " \\| ".join(f'`"{a}"`' for a in typing.get_args(annotation))
    s = str(annotation).replace("typing.", "")
    if isinstance(annotation, type):
        s = annotation.__name__
    return s.replace("|", "\\|")


def _default(field) -> str:
    from pydantic_core import PydanticUndefined

    if field.default is not PydanticUndefined:
        v = field.default
    elif field.default_factory is not None:
        try:
            v = field.default_factory()
        except TypeError:
            return "(computed)"
    else:
        return "required"
    if hasattr(v, "model_dump"):
        return "(section)"
    return f"`{v!r}`" if not isinstance(v, str) else f'`"{v}"`'


def _get(obj, path):
    for p in path:
        obj = getattr(obj, p, None)
        if obj is None:
            return None
    return obj


def _probe(base, key, value):
    """The validator's message when ``key`` is set to an out-of-range ``value``, or None if accepted."""
    from slung import ConfigError

    try:
        base.updated(**{key: value})
    except ConfigError as err:
        msg = str(err)
        return msg.split(": ", 1)[1] if msg.startswith(key) and ": " in msg else msg
    except Exception:  # a probe the schema cannot even express: no bound to report
        return None
    return None


def _bounds(base, key) -> str:
    cur = _get(base, key.split("."))
    if cur is None or isinstance(cur, (bool, str)):
        return ""

    def replaced(x):  # the value with its first number set to x
        if isinstance(cur, (int, float)):
            return type(cur)(x)
        if isinstance(cur, list) and cur:
            first = cur[0]
            if isinstance(first, (int, float)) and not isinstance(first, bool):
                return [type(first)(x)] + list(cur[1:])
            if isinstance(first, list) and first and isinstance(first[0], (int, float)):
                return [[type(first[0])(x)] + list(first[1:])] + [list(r) for r in cur[1:]]
        return None

    notes = []
    for x in (-1, 0):
        v = replaced(x)
        if v is None:
            break
        msg = _probe(base, key, v)
        if msg is not None:
            notes.append(f"{x}: {msg}")
            break
        notes.append(f"{x} accepted")
    if notes and all(n.endswith("accepted") for n in notes):
        return "any finite value" if isinstance(cur, (int, float, list)) else ""
    return "; ".join(notes).replace("|", "\\|")


def config_reference() -> str:
    import slung
    from slung import Scenario

    base = slung.scenarios.get("paper-smooth")
    out = ["# Configuration reference", "",
           "Generated from the pydantic schema (`slung.Scenario`) when this site was built. Every key of a "
           "scenario TOML file is listed with its type, its description and unit, its default, and its bounds. "
           "The *bounds* column quotes the schema's own validators: it shows what happens when the key of a valid "
           "scenario (`paper-smooth`) is set to -1, and then to 0. A list key is probed through its first "
           "entry. `required` means the scenario sets it (built-in scenarios do; see `slung export-config`).",
           "", "Print any scenario with every key and unit: `slung export-config paper-smooth`.", ""]

    def section(model, prefix):
        rows, subs = [], []
        for name, f in model.model_fields.items():
            key = f"{prefix}{name}"
            sub = _submodel(f.annotation)
            if sub is not None and _is_list(f.annotation):  # [[key]]: an array of tables
                desc = _cell(f.description or "")
                rows.append(f"| `{key}` | array of tables `[[{key}]]`, each with the keys of `{key}[]` below "
                            f"| {desc} | {_default(f)} | |")
                subs.append((sub, key + "[]", f))
                continue
            if sub is not None:
                subs.append((sub, key, f))
                continue
            desc = _cell(f.description or "")
            rows.append(f"| `{key}` | {_type_name(f.annotation)} | {desc} | {_default(f)} | {_bounds(base, key)} |")
        if rows:
            title = prefix.rstrip(".") or "top level"
            doc = (model.__doc__ or "").strip().split("\n\n")[0].replace("\n", " ")
            out.extend([f"## `{title}`" if prefix else "## Top level", ""])
            if doc and prefix:
                out.extend([doc, ""])
            out.extend(["| key | type | description, unit | default | bounds |", "|---|---|---|---|---|", *rows, ""])
        for sub, key, _ in subs:
            section(sub, key + ".")

    section(Scenario, "")
    return "\n".join(out) + "\n"


# ---- command reference -------------------------------------------------------------------------

def _real_command(name, cmd):
    from slung.cli import _main

    target = _main.LAZY_COMMANDS.get(name)
    if target:
        mod, attr = target.split(":")
        return getattr(importlib.import_module(mod), attr)
    return cmd


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;").replace("|", "\\|")


def cli_reference() -> str:
    import click

    from slung.cli import main

    out = ["# Command reference", "",
           "Generated from the command line's own definitions when this site was built "
           "(`slung COMMAND --help` prints the same).", "",
           "Exit status: 0 on success, 2 on bad input (a one-line `error: <field>: <problem>`), 3 when a run "
           "diverged, 4 when `certify` has no verified certificate.", ""]
    root = click.Context(main, info_name="slung")
    for name in sorted(main.list_commands(root)):
        cmd = _real_command(name, main.get_command(root, name))
        ctx = click.Context(cmd, info_name=name, parent=root)
        out += [f"## `slung {name}`", "", "```text", cmd.get_usage(ctx).strip(), "```", ""]
        if cmd.help:
            out += [click.unstyle(cmd.help).strip(), ""]
        rows = []
        for p in cmd.params:
            if isinstance(p, click.Argument):
                rows.append(f"| `{p.human_readable_name}` | argument | {'required' if p.required else 'optional'} |")
                continue
            rec = p.get_help_record(ctx)
            if rec is None:
                continue
            opts, helptext = rec
            rows.append(f"| {_cell(opts)} | option | {_cell(helptext)} |")
        if rows:
            out += ["| name | kind | help |", "|---|---|---|", *rows, ""]
    return "\n".join(out) + "\n"


# ---- scenarios ---------------------------------------------------------------------------------

def scenario_table() -> str:
    import slung

    descs = getattr(slung.scenarios, "DESCRIPTIONS", {})
    out = ["| name | description | n | duration (s) | reference | allocation |", "|---|---|---|---|---|---|"]
    for name, text in descs.items():
        try:
            sc = slung.scenarios.get(name)
            ref = f"{sc.reference.kind}, warp {sc.reference.warp:g} s"
            out.append(f"| `{name}` | {text} | {sc.team.n} | {sc.sim.duration:g} | {ref} | {sc.allocation.method} |")
        except Exception as err:  # a scenario that cannot be built is shown, not hidden
            out.append(f"| `{name}` | {text} | | | could not be built: {str(err).splitlines()[0]} | |")
    return "\n".join(out) + "\n"


# ---- mkdocs events -----------------------------------------------------------------------------

def on_files(files, config):
    for uri, make in (("reference/config.md", config_reference), ("reference/cli.md", cli_reference)):
        files.append(File.generated(config, uri, content=make()))
    return files


def on_page_markdown(markdown, page, config, files):
    if SCENARIO_MARKER in markdown:
        markdown = markdown.replace(SCENARIO_MARKER, scenario_table())
    return markdown
