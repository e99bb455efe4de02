"""The method registry: every method the command line offers is registered, and every
method's exported graph takes the bundle's inputs by their names (docs/bundle.md), through the
one module that owns them (bundle/graph.py)."""

from __future__ import annotations

import inspect
import typing

from faceret_train.bundle.format import INPUT_NAMES, TABLE_INPUTS
from faceret_train.bundle.graph import BundleGraph, Tables
from faceret_train.checkpoint import DEFAULT_KIND
from faceret_train.methods import DEFAULT_METHOD, METHOD_NAMES
from faceret_train.methods.registry import METHODS, method_of


def test_the_registry_holds_exactly_the_methods_the_command_line_offers() -> None:
    assert sorted(METHODS) == sorted(METHOD_NAMES)
    assert DEFAULT_METHOD in METHODS and DEFAULT_KIND in METHODS
    for name, method in METHODS.items():
        assert method.name == name
    assert method_of({}) is METHODS[DEFAULT_KIND]  # a checkpoint without "kind"


def test_every_graph_takes_the_bundle_inputs_by_name() -> None:
    for name, method in METHODS.items():
        graph = method.graph
        cls = graph if isinstance(graph, type) else typing.get_type_hints(graph)["return"]
        params = list(inspect.signature(cls.forward).parameters)[1:]  # after self
        assert params == INPUT_NAMES, name
        # the inputs are written once: a method gives its two directions, never a forward
        assert issubclass(cls, BundleGraph) and cls.forward is BundleGraph.forward, name
    assert list(Tables._fields) == TABLE_INPUTS
    assert INPUT_NAMES[2:] == [f"{c}_{t}" for c in "ab" for t in Tables._fields]
