"""Griffe extension for the API reference (mkdocs.yml, `extensions`): a dataclass field is shown
with its default value, not with the source that sets it.

The solvers, the scenario dataclasses and the other option objects are `equinox.Module`s and
dataclasses whose fields read `scheme: str = eqx.field(static=True, default="rk4")` or
`forward: str = eqx.field(static=True, default=FORWARD)` in the source; griffe, which reads the
source, would print that call. Here every field of a public dataclass gets the `repr` of its
actual default (`'rk4'`, `'dopri8'`, `398600.4418`), read from the imported class, and a field
without a default gets no value at all. Class variables and module constants are left as
griffe reads them.
"""

from __future__ import annotations

import dataclasses
import importlib

import griffe


def _classes(module: griffe.Module):
    for member in module.members.values():
        if member.is_alias:
            continue
        if member.is_module:
            yield from _classes(member)
        elif member.is_class:
            yield member


class FieldDefaults(griffe.Extension):
    """Replace each dataclass field's value by the repr of its default (or by nothing)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        if pkg.name != "sff_jax":
            return
        for cls in _classes(pkg):
            try:
                runtime = getattr(importlib.import_module(cls.module.path), cls.name)
            except (ImportError, AttributeError):
                continue
            if not (isinstance(runtime, type) and dataclasses.is_dataclass(runtime)):
                continue
            fields = {f.name: f for f in dataclasses.fields(runtime)}
            for name, member in cls.members.items():
                if member.is_alias or not member.is_attribute or name not in fields:
                    continue
                default = fields[name].default
                member.value = None if default is dataclasses.MISSING else repr(default)
