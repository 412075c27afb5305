"""Reading a finished modelDescription.xml: the one walk over its variables that the tooling shares."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Dict, Iterator, Tuple
from xml.etree.ElementTree import Element

TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")


def scalar_variables(model_description: bytes) -> Iterator[Tuple[Element, Element]]:
    """(ScalarVariable, its type element: Real, Integer, ...) of every variable of a model description."""
    for sv in ET.fromstring(model_description).iter("ScalarVariable"):
        yield sv, next(ch for ch in sv if ch.tag in TYPES)


def value_references(model_description: bytes) -> Dict[str, int]:
    """name -> value reference of every variable."""
    return {sv.get("name"): int(sv.get("valueReference")) for sv, _ in scalar_variables(model_description)}
