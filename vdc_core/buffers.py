"""Flat output buffers of the compiled kernels, described once.

A 1 kHz kernel writes all of its outputs into one freshly allocated float64 buffer
(docs/decisions.md 13); the result object hands out views into it. This module holds the
one description of such a buffer:

* a result class declares its buffer fields in order, each as an `Out(shape...)`
  descriptor (the shape may name dimensions, e.g. `Out("m", 6)`), so an IDE and mypy see
  every field with its type;
* `BufferLayout.of_record(cls, **dims)` turns that declaration into offsets and sizes for
  given dimensions, and `layout.views(buf)` into named arrays;
* `field_index(cls)` gives the kernel's integer indices (a namedtuple, a compile-time
  constant for numba): the kernel reads field `tau` at `out[off[O.tau]:off[O.tau + 1]]`
  with `off = layout.offsets`, and no index is ever typed by hand.

`BufferLayout.of(fields)` builds a layout from a plain ordered list of (name, shape).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass
from typing import Any, overload

import numpy as np

Shape = tuple[int, ...]


class Out:
    """One field of a result's flat buffer: a read-only, typed view of the buffer.

    Args:
        *shape: the field's shape; each entry an int or an expression in the layout's
            dimensions (`"n"`, `"2 * n + 6"`).

    The owning class must provide `buf` (the buffer) and `layout` (its BufferLayout); the
    view is made on access, so an unread field costs nothing.
    """

    __slots__ = ("shape", "name", "index")

    def __init__(self, *shape: int | str):
        self.shape = shape
        self.name = ""
        self.index = -1

    def __set_name__(self, owner: type, name: str) -> None:
        fields = owner.__dict__.get("_out_fields")
        if fields is None:
            fields = []
            owner._out_fields = fields  # type: ignore[attr-defined]
        if self in fields:  # dataclass(slots=True) rebuilds the class, which names it again
            return
        self.name, self.index = name, len(fields)
        fields.append(self)

    def resolve(self, dims: dict[str, int]) -> Shape:
        """The concrete shape for the given dimensions."""
        return tuple(int(s) if isinstance(s, int) else int(eval(s, {"__builtins__": {}}, dims)) for s in self.shape)

    @overload
    def __get__(self, obj: None, owner: type) -> Out: ...

    @overload
    def __get__(self, obj: object, owner: type) -> np.ndarray: ...

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        lo, hi, shape = obj.layout.spans[self.index]
        v = obj.buf[lo:hi]
        return v if shape is None else v.reshape(shape)


def out_fields(cls: type) -> list[Out]:
    """The `Out` fields declared in the body of a result class, in declaration order."""
    return list(cls.__dict__.get("_out_fields", []))


def field_index(cls: type) -> Any:
    """Integer index of every `Out` field of `cls`, as a namedtuple (numba reads it as a constant)."""
    names = [f.name for f in out_fields(cls)]
    return namedtuple(f"{cls.__name__}Index", names)(*range(len(names)))


@dataclass(frozen=True)
class BufferLayout:
    """Offsets of named fields in one flat float64 buffer, in declaration order.

    Attributes:
        names: field names.
        shapes: field shapes.
        offsets: int64 (len(names) + 1,): field k is buf[offsets[k]:offsets[k + 1]];
            offsets[-1] is the buffer size. The kernels take this array.
        spans: per field (start, stop, shape or None if 1-D), as Python ints for cheap views.
    """

    names: tuple[str, ...]
    shapes: tuple[Shape, ...]
    offsets: np.ndarray
    spans: tuple[tuple[int, int, Shape | None], ...]

    @classmethod
    def of(cls, fields: list[tuple[str, Shape]] | tuple[tuple[str, Shape], ...]) -> BufferLayout:
        """A layout from an ordered list of (name, shape)."""
        names = tuple(n for n, _ in fields)
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate field names in {names}")
        shapes = tuple(tuple(int(d) for d in sh) for _, sh in fields)
        sizes = [int(np.prod(sh, dtype=np.int64)) for sh in shapes]
        offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)]).astype(np.int64)
        spans = tuple((int(offsets[k]), int(offsets[k + 1]), sh if len(sh) != 1 else None)
                      for k, sh in enumerate(shapes))
        return cls(names=names, shapes=shapes, offsets=offsets, spans=spans)

    @classmethod
    def of_record(cls, record: type, **dims: int) -> BufferLayout:
        """The layout of a result class's `Out` fields for the given dimensions."""
        return cls.of([(f.name, f.resolve(dims)) for f in out_fields(record)])

    @property
    def size(self) -> int:
        """Number of float64 elements of the whole buffer."""
        return int(self.offsets[-1])

    def slice(self, name: str) -> slice:
        lo, hi, _ = self.spans[self._find(name)]
        return slice(lo, hi)

    def view(self, buf: np.ndarray, name: str) -> np.ndarray:
        """Field `name` of `buf` as an array of its shape (a view)."""
        return buf[self.slice(name)].reshape(self.shapes[self._find(name)])

    def views(self, buf: np.ndarray) -> dict[str, np.ndarray]:
        """Every field of `buf`, by name (views)."""
        return {n: buf[lo:hi].reshape(sh) for n, (lo, hi, _), sh in zip(self.names, self.spans, self.shapes,
                                                                           strict=True)}

    def _find(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no field {name!r}; fields: {', '.join(self.names)}") from None
