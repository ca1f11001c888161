"""Every public name is documented, and documented parameters cover every argument.

In the spirit of python-control's ``docstrings_test.py``: a function whose docstring has a
``Parameters`` section must name each of its arguments there.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

MODULES = [
    "quadx",
    "quadx.model",
    "quadx.codegen",
    "quadx.linearize",
    "quadx.mpc",
    "quadx.campaign",
    "quadx.sim",
    "quadx.viz",
    "quadx.bench",
    "quadx.demo",
    "quadx.errors",
    "quadx.names",
]


def _public(module_name):
    mod = importlib.import_module(module_name)
    for name in getattr(mod, "__all__", []):
        obj = getattr(mod, name)
        if inspect.isfunction(obj) or inspect.isclass(obj):
            yield f"{module_name}.{name}", obj


CASES = [case for m in MODULES for case in _public(m)]


@pytest.mark.parametrize(("qualname", "obj"), CASES, ids=[c[0] for c in CASES])
def test_public_names_have_docstrings(qualname, obj):
    doc = inspect.getdoc(obj)
    assert doc and len(doc.splitlines()[0]) <= 100, f"{qualname} needs a docstring with a short summary line"
    if inspect.isfunction(obj) and "Parameters\n----------" in doc:
        params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
        missing = [p for p in params if p not in doc]
        assert not missing, f"{qualname}: undocumented parameters {missing}"
