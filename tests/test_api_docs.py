"""Every public function and class has a docstring."""

import inspect

import slung
import slung.allocation
import slung.certify
import slung.control
import slung.dynamics
import slung.reference
import slung.scenarios


def _public(mod):
    names = getattr(mod, "__all__", None) or [n for n in dir(mod) if not n.startswith("_")]
    for name in names:
        obj = getattr(mod, name)
        if (inspect.isfunction(obj) or inspect.isclass(obj)) and getattr(obj, "__module__", "").startswith("slung"):
            yield f"{mod.__name__}.{name}", obj


def test_public_api_is_documented():
    missing = []
    for mod in (slung, slung.dynamics, slung.control, slung.certify, slung.allocation, slung.reference,
                slung.scenarios):
        for name, obj in _public(mod):
            if not (inspect.getdoc(obj) or "").strip():
                missing.append(name)
    assert not missing, f"undocumented: {missing}"
