"""Making the small frozen dataclasses an analysis builds by the hundred, quickly.

A frozen dataclass' ``__init__`` sets each field through ``object.__setattr__`` (its
frozen ``__setattr__`` refuses plain assignment): ~0.3 us a field, ~4 us for a record of
a dozen fields, and an analysis makes ~100 of them (a skeleton's DH frames and joints,
the body's segments and their parameters).  :func:`make_frozen` fills the instance's
``__dict__`` in one update instead: the same instance (equal, same hash, still frozen).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, TypeVar

__all__ = ["make_frozen"]

T = TypeVar("T")


@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    """The fields of ``cls``, in order; TypeError for a class :func:`make_frozen` cannot
    fill (not a frozen dataclass, slots, a ``__post_init__`` or a field not set by
    ``__init__``)."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or hasattr(cls, "__post_init__") \
            or "__slots__" in cls.__dict__:
        raise TypeError(f"{cls.__name__}: not a plain frozen dataclass")
    fields = dataclasses.fields(cls)
    if any(not f.init for f in fields):
        raise TypeError(f"{cls.__name__}: a field not set by __init__")
    return tuple(f.name for f in fields)


def make_frozen(cls: type[T], *values: Any) -> T:
    """``cls(*values)`` for a frozen dataclass given every field, in order (no defaults
    filled in, no conversion: what the generated ``__init__`` would store)."""
    names = _field_names(cls)
    if len(values) != len(names):
        raise TypeError(f"{cls.__name__}: {len(names)} fields, {len(values)} values given")
    obj = object.__new__(cls)
    obj.__dict__.update(zip(names, values, strict=True))  # (lengths checked above)
    return obj
