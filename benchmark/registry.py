"""Name -> lazy "module:attr" registries for methods and protocols, open to plugins.

Built-in entries are listed in `vinebench.methods.catalogue` and `vinebench.protocols.catalogue`.
Third-party packages add entries through the entry-point groups `vinebench.methods` and
`vinebench.protocols`; the entry point's name is the registered name and its value the target.

`resolve_method(spec)` is how every command and module turns a method spec ('name' or
'name+variant') into its entry and full config, and `ResolvedMethod.build()` how it builds one.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, replace
from importlib.metadata import entry_points
from typing import Any

from vinebench.errors import UnknownNameError, VinebenchError, unknown_name


@dataclass(frozen=True)
class Registration:
    name: str
    target: str
    origin: str


class Registry:
    """Names of one kind of thing ("method" or "protocol"), each bound to a "module:attr" target."""

    def __init__(self, kind: str, group: str, builtins: str):
        self.kind = kind
        self.group = group
        self._builtins = builtins
        self._entries: dict[str, Registration] | None = None
        self._loaded: dict[str, Any] = {}

    def register(self, name: str, target: str, origin: str = "runtime") -> None:
        """Bind `name` to `target`; a name that is taken is refused."""
        entries = self._all()
        if ":" not in target:
            raise VinebenchError(f"{self.kind} {name!r}: target {target!r} must be 'module:attr'")
        if name in entries:
            raise VinebenchError(
                f"{self.kind} name {name!r} is already registered (by {entries[name].origin}, "
                f"target {entries[name].target}); choose another name for {target}")
        entries[name] = Registration(name, target, origin)

    def unregister(self, name: str) -> None:
        self._all().pop(self.resolve(name), None)
        self._loaded.pop(name, None)

    def names(self) -> list[str]:
        return sorted(self._all())

    def registration(self, name: str) -> Registration:
        return self._all()[self.resolve(name)]

    def resolve(self, name: str) -> str:
        entries = self._all()
        if name in entries:
            return name
        raise unknown_name(f"unknown {self.kind} {name!r}", name, entries,
                           f"`vinebench list {self.kind}s` shows them all")

    def load(self, name: str, expected: type | None = None) -> Any:
        """The object the name points at, imported on first use (checked to be an `expected`)."""
        name = self.resolve(name)
        if name not in self._loaded:
            reg = self._all()[name]
            module_name, _, attr = reg.target.partition(":")
            try:
                obj: Any = importlib.import_module(module_name)
                for part in attr.split("."):
                    obj = getattr(obj, part)
            except (ImportError, AttributeError) as exc:
                raise VinebenchError(
                    f"{self.kind} {name!r} ({reg.origin}) cannot be loaded from {reg.target}: {exc}; "
                    "check that its package is installed") from None
            self._loaded[name] = obj
        obj = self._loaded[name]
        if expected is not None and not isinstance(obj, expected):
            raise VinebenchError(
                f"{self.kind} {name!r} ({self._all()[name].target}) is a {type(obj).__name__}, "
                f"not a {expected.__module__}.{expected.__qualname__}")
        return obj

    def _all(self) -> dict[str, Registration]:
        if self._entries is None:
            self._entries = {}
            builtins = importlib.import_module(self._builtins)
            for name, target in builtins.ENTRIES.items():
                self._entries[name] = Registration(name, target, "vinebench")
            for ep in entry_points(group=self.group):
                dist = ep.dist.name if ep.dist is not None else "unknown distribution"
                self.register(ep.name, ep.value, origin=f"plugin {dist}")
        return self._entries


methods = Registry("method", "vinebench.methods", "vinebench.methods.catalogue")
protocols = Registry("protocol", "vinebench.protocols", "vinebench.protocols.catalogue")


@dataclass(frozen=True)
class ResolvedMethod:
    """A method spec resolved: its registered `name`, `variant`, `entry` and full `config` (the
    entry's defaults, updated by the variant's keys and any overrides)."""

    spec: str
    name: str
    variant: str | None
    entry: Any  # vinebench.methods.base.MethodEntry
    config: dict[str, Any]

    @property
    def meta(self):
        return self.entry.meta

    @property
    def learned(self) -> bool:
        return self.entry.meta.learned

    def with_config(self, known_only: bool = False, **overrides: Any) -> ResolvedMethod:
        """The method with config overrides; `known_only` leaves out those the method has no
        setting for (a handcrafted method has no device), else they are refused."""
        if known_only:
            overrides = {k: v for k, v in overrides.items() if k in self.config}
        return replace(self, config=self.entry.config_for(self.variant, **overrides))

    def training(self) -> dict[str, Any]:
        """The entry's declared training for this variant: recipe name -> settings."""
        return self.entry.training_for(self.variant)

    def build(self):
        """The method, built by the entry's factory from the full config."""
        return self.entry.factory(dict(self.config))


def resolve_method(spec: str, **overrides: Any) -> ResolvedMethod:
    """'name' or 'name+variant' resolved to its entry and full config, with config overrides;
    an unknown name, variant or setting is an UnknownNameError that names the closest known."""
    from vinebench.methods.base import MethodEntry

    name, variant = parse_method_spec(spec)
    entry = methods.load(name, MethodEntry)
    return ResolvedMethod(spec, name, variant, entry, entry.config_for(variant, **overrides))


def parse_method_spec(spec: str) -> tuple[str, str | None]:
    """'name' or 'name+variant' -> (name, variant), whether or not they are registered (a report
    reads records of methods that may not be installed)."""
    name, plus, variant = spec.partition("+")
    if plus and not variant:
        raise UnknownNameError(f"method {spec!r} names no variant after '+'")
    return name, (variant or None)


def build_method(spec: str, **overrides: Any):
    """The method named by 'name' or 'name+variant', built with optional config overrides."""
    return resolve_method(spec, **overrides).build()


def protocol(name: str):
    """The Protocol registered under `name`."""
    from vinebench.protocols.base import Protocol

    return protocols.load(name, Protocol)
