"""Parameter changes at run time: validated in the on-set callback, applied in the post-set one.

rclpy calls a node's on-set callbacks before a change is stored (they may refuse it: the
change is then not made at all, as ``ros2 param set`` shows) and its post-set callbacks after
it was stored. :func:`parameter_rules` gives a node its one :class:`ParameterRules`, which
installs one callback of each kind: ``check(changes)`` functions only validate (raise a
``ValueError``, e.g. a RacecarError, naming the parameter, the value and what is allowed; they
set nothing), ``apply(names)`` functions take the accepted change into the node's state. A
refusal is the check's one line, also logged as a warning; the node keeps running.
Ranges of a descriptor are refused before any check (param_checks.RangeRefusals).
"""
from __future__ import annotations

from typing import Callable, Iterable

from rcl_interfaces.msg import SetParametersResult


class ParameterRules:
    """The checks and appliers of one node's parameters (see the module doc)."""

    def __init__(self, node):
        self.node = node
        self._checks: list[tuple[frozenset[str] | None, Callable[[dict], None]]] = []
        self._appliers: list[tuple[frozenset[str] | None, Callable[[set[str]], None]]] = []
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_applied)

    @staticmethod
    def _matches(names: frozenset[str] | None, changed: Iterable[str]) -> bool:
        """True when one of ``changed`` is in ``names`` (or under one of its 'prefix.' entries)."""
        if names is None:
            return True
        prefixes = [p for p in names if p.endswith(".")]
        return any(n in names or any(n.startswith(p) for p in prefixes) for n in changed)

    def check(self, fn: Callable[[dict], None], names: Iterable[str] | None = None) -> None:
        """Validate with ``fn(changes)`` (name -> new value) when one of ``names`` changes (a
        name ending in '.' is a prefix; None: every change). ``fn`` raises to refuse."""
        self._checks.append((frozenset(names) if names is not None else None, fn))

    def apply(self, fn: Callable[[set[str]], None], names: Iterable[str] | None = None) -> None:
        """Call ``fn(changed names)`` after an accepted change of one of ``names`` (as in :meth:`check`)."""
        self._appliers.append((frozenset(names) if names is not None else None, fn))

    def value(self, name: str, changes: dict):
        """The value ``name`` has once ``changes`` are made (for a check reading other parameters)."""
        return changes[name] if name in changes else self.node.get_parameter(name).value

    def _on_set(self, params) -> SetParametersResult:
        changes = {p.name: p.value for p in params}
        for names, fn in self._checks:
            if not self._matches(names, changes):
                continue
            try:
                fn(changes)
            except (TypeError, ValueError) as e:
                self.node.get_logger().warn(f"parameter change refused: {e}")
                return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _on_applied(self, params) -> None:
        changed = {p.name for p in params}
        for names, fn in self._appliers:
            if self._matches(names, changed):
                fn(changed)


def parameter_rules(node) -> ParameterRules:
    """The node's one :class:`ParameterRules` (made, and its two callbacks installed, on first use)."""
    rules = getattr(node, "_racecar_parameter_rules", None)
    if rules is None:
        rules = ParameterRules(node)
        node._racecar_parameter_rules = rules
    return rules
