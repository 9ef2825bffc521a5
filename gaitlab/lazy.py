"""A read-only mapping whose content is made when it is first read.

An analysis computes some things only for whoever reads them (model.json's record when
the record is not written, the reconstruction errors and the skeleton's points when no
report asks for them): :class:`LazyMapping` holds the function that makes them and runs
it once, on the first read.  The function must read only values that no longer change
(the analysis' final results), so that the content is what computing it at once would
have given.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any, TypeVar

__all__ = ["LazyMapping"]

V = TypeVar("V")


class LazyMapping(Mapping[str, V]):
    """A read-only mapping whose content ``build()`` makes when it is first read."""

    __slots__ = ("_build", "_data")

    def __init__(self, build: Callable[[], dict[str, V]]):
        self._build: Callable[[], dict[str, V]] | None = build
        self._data: dict[str, V] | None = None

    def _content(self) -> dict[str, V]:
        if self._data is None:
            build, self._build = self._build, None
            self._data = build()  # type: ignore[misc]  (set once, with _build cleared)
        return self._data

    def __getitem__(self, key: str) -> V:
        return self._content()[key]

    def __contains__(self, key: object) -> bool:
        return key in self._content()

    def __iter__(self) -> Iterator[str]:
        return iter(self._content())

    def __len__(self) -> int:
        return len(self._content())

    def __repr__(self) -> str:
        return f"LazyMapping({self._content()!r})"

    def __reduce__(self) -> Any:  # a copy or pickle holds the content, not the function
        return dict, (self._content(),)
