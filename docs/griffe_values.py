"""Griffe extension for the API reference (mkdocs.yml, `extensions`): a dataclass field is shown
with its default value, not with the source that sets it.

The solvers, the scenario dataclasses and the other option objects are `equinox.Module`s and
dataclasses whose fields read `scheme: str = eqx.field(static=True, default="rk4")` or
`forward: str = eqx.field(static=True, default=FORWARD)` in the source; griffe, which reads the
source, would print that call. Here every field of a public dataclass gets the `repr` of its
actual default (`'rk4'`, `'dopri8'`, `398600.4418`), read from the imported class, and a field
without a default gets no value at all. Likewise a function parameter whose default is a
module constant's name (`adjoint=DEFAULT_ADJOINT`, `rtol=DEFAULT_RTOL`) is shown with that
constant's value. Class variables and module constants are left as griffe reads them.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re

import griffe

CONSTANT = re.compile(r"[A-Z_][A-Z0-9_]*")


def _objects(module: griffe.Module):
    """Every class and function defined in `module` and its submodules (no aliases)."""
    for member in module.members.values():
        if member.is_alias:
            continue
        if member.is_module:
            yield from _objects(member)
        elif member.is_class or member.is_function:
            yield member


def _runtime(obj):
    try:
        return getattr(importlib.import_module(obj.module.path), obj.name)
    except (ImportError, AttributeError):
        return None


def _constant_defaults(function: griffe.Function, runtime) -> None:
    try:
        signature = inspect.signature(runtime)
    except (TypeError, ValueError):
        return
    for parameter in function.parameters:
        if parameter.default is not None and CONSTANT.fullmatch(str(parameter.default)):
            actual = signature.parameters.get(parameter.name)
            if actual is not None and actual.default is not inspect.Parameter.empty:
                parameter.default = repr(actual.default)


class FieldDefaults(griffe.Extension):
    """Replace each dataclass field's value by the repr of its default (or by nothing), and a
    parameter default that names a constant by the constant's value."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        if pkg.name != "sff_jax":
            return
        for obj in _objects(pkg):
            runtime = _runtime(obj)
            if runtime is None:
                continue
            if obj.is_function:
                _constant_defaults(obj, runtime)
                continue
            for name, member in obj.members.items():
                if not member.is_alias and member.is_function:
                    method = getattr(runtime, name, None)
                    if method is not None:
                        _constant_defaults(member, method)
            if not (isinstance(runtime, type) and dataclasses.is_dataclass(runtime)):
                continue
            fields = {f.name: f for f in dataclasses.fields(runtime)}
            for name, member in obj.members.items():
                if member.is_alias or not member.is_attribute or name not in fields:
                    continue
                default = fields[name].default
                member.value = None if default is dataclasses.MISSING else repr(default)
