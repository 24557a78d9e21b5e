"""Click building blocks shared by every command: lazy groups, list parameter types."""
from __future__ import annotations

import importlib

import click


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def __init__(self, *args, lazy=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy = dict(lazy or {})

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(self.lazy))

    def get_command(self, ctx, name):
        if name in self.lazy:
            module, attr = self.lazy[name].split(":")
            return getattr(importlib.import_module(module), attr)
        return super().get_command(ctx, name)


class NameList(click.ParamType):
    """A comma-separated list of names, optionally from a fixed set of choices."""

    name = "names"

    def __init__(self, choices=None):
        self.choices = choices

    def convert(self, value, param, ctx):
        if isinstance(value, (list, tuple)):
            return list(value)
        items = [v.strip() for v in str(value).split(",") if v.strip()]
        if not items:
            self.fail("expected a comma-separated list", param, ctx)
        if self.choices is not None:
            bad = [v for v in items if v not in self.choices]
            if bad:
                self.fail(f"unknown {', '.join(bad)} (choose from {', '.join(self.choices)})",
                          param, ctx)
        return items


class NumberList(click.ParamType):
    """A comma-separated list of numbers → tuple of floats, each times ``scale``.

    ``valid(v)`` is checked on every scaled value (``requirement`` is the
    error when one fails); values given as a list or tuple (from Python)
    are taken as already scaled.
    """

    name = "list"

    def __init__(self, valid=None, requirement="need one or more numbers", scale=1.0):
        self.valid, self.requirement, self.scale = valid, requirement, scale

    def convert(self, value, param, ctx):
        if isinstance(value, (tuple, list)):
            return tuple(float(v) for v in value)
        try:
            vals = tuple(float(v) * self.scale for v in str(value).split(",") if v.strip())
        except ValueError:
            self.fail(f"{value!r} is not a comma-separated list of numbers", param, ctx)
        if not vals or (self.valid is not None and not all(self.valid(v) for v in vals)):
            self.fail(f"{value!r}: {self.requirement}", param, ctx)
        return vals
