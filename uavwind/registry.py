"""Named registries: wind models, strategies, sensors and backends are each found by name.

One helper for every pluggable kind, so that adding a component is writing one module and
registering it once, and every error for an unknown name reads the same way.
"""

from __future__ import annotations

from typing import Any, Generic, Iterator, Mapping, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    """A mapping from names to components of one kind (``kind`` names it in messages).

    Components are registered once at import of the module that defines them (or of a
    user's own module, e.g. a test file); a name can be registered only once, so two
    modules never silently replace each other's component.
    """

    def __init__(self, kind: str):
        self.kind = kind
        self._items: dict[str, T] = {}

    def register(self, name: str, item: T | None = None):
        """Register ``item`` under ``name``; without ``item``, a decorator that registers
        what it decorates.  Returns the item."""

        def add(obj: T) -> T:
            if name in self._items and self._items[name] is not obj:
                raise ValueError(f"{self.kind} {name!r} is registered already")
            self._items[name] = obj
            return obj

        return add if item is None else add(item)

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests and interactive sessions that redefine a component)."""
        self._items.pop(name, None)

    def get(self, name: str) -> T:
        """The component called ``name``; ``KeyError`` naming the allowed names otherwise."""
        try:
            return self._items[name]
        except KeyError:
            raise KeyError(f"unknown {self.kind} {name!r}; allowed: {', '.join(self.names())}") from None

    def names(self) -> list[str]:
        """The registered names, sorted."""
        return sorted(self._items)

    def items(self):
        return self._items.items()

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, name: str) -> T:
        return self.get(name)



def no_rules(table: Mapping[str, Any]) -> list:
    """The cross-key rules of a component table that has none."""
    del table
    return []
