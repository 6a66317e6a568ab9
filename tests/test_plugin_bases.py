"""The plug-in bases (slung.plugins): adapters for plain functions, hooks with defaults, and a
one-line error at build() for anything that would otherwise be silently ignored."""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

import slung
from slung import allocation, plugins
from slung.control import Hierarchical

SRC = Path(__file__).resolve().parents[1] / "src" / "slung"


def _sc(**changes):
    return slung.scenarios.get("paper-smooth").updated(**{"sim.duration": 0.01, **changes})


def test_plain_functions_are_wrapped_by_one_adapter_per_role():
    b = slung.build(_sc(), allocation=allocation.min_norm)
    assert isinstance(b.controller.allocate, plugins.FunctionAllocation)
    assert b.controller.allocate.fn is allocation.min_norm
    assert isinstance(b.reference, plugins.FunctionReference)
    # the adapters compare by the function, so two builds share one compiled program
    assert slung.build(_sc(), allocation=allocation.min_norm).static == b.static


class _Split(plugins.Allocation):
    """An even split whose ``team`` hook records that it was called."""

    calls: list = []

    def __call__(self, F, team):
        n = team.a.shape[0]
        import jax.numpy as jnp

        return jnp.broadcast_to(F / n, (n, 3))

    def team(self, sc, plant, base):
        self.calls.append(sc.team.n)
        return base


def test_a_subclass_hook_is_called_without_being_probed():
    _Split.calls.clear()
    slung.build(_sc(), allocation=_Split())
    assert _Split.calls == [3]


class _Misspelt(plugins.Allocation):
    def __call__(self, F, team):
        return F

    def teem(self, sc, plant, base):  # meant: team
        return base


def test_a_misspelt_hook_is_an_error_at_build():
    with pytest.raises(slung.ConfigError, match=r"^allocation: _Misspelt\.teem is not a Allocation hook \(did you mean team\?\)$"):
        slung.build(_sc(), allocation=_Misspelt())


class _Duck:
    """The old protocol: a hook found by probing. Not a Controller, so its init would be ignored."""

    def __call__(self, t, s, ref, p, mem):
        raise AssertionError("never traced")

    def init(self, sc, plant):
        raise AssertionError("never called")


def test_an_object_with_hooks_that_is_not_a_subclass_is_an_error():
    with pytest.raises(slung.ConfigError, match=r"^controller: _Duck has init but is not a slung\.plugins\.Controller"):
        slung.build(_sc(), controller=_Duck())


def test_a_base_without_its_method_cannot_be_made():
    class NoCall(plugins.Controller):
        def init(self, sc, plant):
            return None, None

    with pytest.raises(TypeError, match="abstract"):
        NoCall()


@pytest.mark.parametrize("kw, value, message", [
    ("allocation", 5, r"^allocation: expected a Allocation or a function, got int$"),
    ("controller", "nope", r"^controller\.law: unknown 'nope' \(choose from paper, geometric"),
    ("cables", object(), r"^cables: expected a slung\.dynamics\.CableModel, got object$"),
    ("attitude", Hierarchical, r"^attitude: Hierarchical is a class; pass an instance$"),
    ("reference", (np.sin,), r"^reference: expected a function or a \(function, params\) pair$"),
])
def test_bad_plugins_are_one_line_errors_naming_the_argument(kw, value, message):
    with pytest.raises(slung.ConfigError, match=message):
        slung.build(_sc(), **{kw: value})


def test_register_refuses_what_is_not_a_plugin():
    with pytest.raises(slung.ConfigError, match=r"^allocation\.method: expected a Allocation or a function, got int$"):
        slung.register_allocation("five", 5)
    assert "five" not in slung._registry.ALLOCATIONS


def test_built_ins_are_registered_in_one_place():
    p = subprocess.run(["grep", "-rln", r"\.register(", str(SRC)], capture_output=True, text=True)
    files = sorted(Path(f).name for f in p.stdout.split())
    assert files == ["_builtins.py", "plugins.py"], files


def test_a_controller_that_returns_none_is_a_one_line_error():
    def broken(t, s, ref, p, mem):
        return None

    with pytest.raises(slung.ConfigError, match=r"^controller: .*broken must return \(Inputs, memory, ControlOut\), got NoneType$"):
        slung.simulate(_sc(), controller=broken)


# ------------------------------------------------------------------------------ entry points

_PLUGIN = '''
import jax.numpy as jnp


def even(F, team):
    """Every cable carries F / n."""
    n = team.a.shape[0]
    return jnp.broadcast_to(F / n, (n, 3))
'''

_CHECK = r'''
import sys
import slung
sc = slung.load_scenario(sys.argv[1])
b = slung.build(sc)
print(sc.allocation.method, type(b.controller.allocate).__name__, b.controller.allocate.fn.__module__)
'''


def _installed_package(root: Path) -> Path:
    """A tiny installed package on a path of its own: its module and its .dist-info with the
    entry point, as pip would leave them (read by the real importlib.metadata)."""
    site = root / "site"
    (site / "slung_even").mkdir(parents=True)
    (site / "slung_even" / "__init__.py").write_text(_PLUGIN)
    info = site / "slung_even-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: slung-even\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text('[slung.plugins]\nallocation.even = slung_even:even\n')
    return site


def _run(code, *args, path=None):
    import os
    import sys

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(SRC.parent)] + ([str(path)] if path else []))
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=300)


def test_an_installed_package_adds_a_plugin_through_an_entry_point(tmp_path):
    site = _installed_package(tmp_path)
    toml = tmp_path / "even.toml"
    text = _sc().to_toml()
    assert 'method = "paper"' in text
    toml.write_text(text.replace('method = "paper"', 'method = "slung-even:even"', 1))
    p = _run(_CHECK, toml, path=site)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["slung-even:even", "FunctionAllocation", "slung_even"]
    # the same file without the package: one line that names the missing package
    p = _run(_CHECK, toml)
    assert p.returncode != 0
    last = p.stderr.strip().splitlines()[-1]
    assert last.endswith("allocation.method: 'slung-even:even' comes from the package slung-even, which is not "
                         "installed (pip install slung-even)"), p.stderr[-2000:]
