"""Every real parameter of an FMU at the extremes of its declared range (run in a child process by
test_parameter_extremes.py): the bounds themselves, the smallest subnormal 5e-324, +-1e-300, +-1e300 and 0 where
the range holds them.  Each value is either refused at initialisation with a message that names the parameter, or
runs 200 steps of 1 ms (a sine on every input) with finite outputs, every call fmi2OK.  Prints one JSON line:
{"name=value": ["refused" | "ran" | "<what went wrong>", outputs after the run]}.
"""
from __future__ import annotations

import json
import math
import sys

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

CANDIDATES = (5e-324, -5e-324, 1e-300, -1e-300, 1e300, -1e300, 0.0)


def main(path: str) -> None:
    md = read_model_description(path)
    messages = []
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(lambda c, n, s, cat, m: messages.append(m.decode(errors="replace")))
    callbacks.allocateMemory, callbacks.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    params = [v for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    inputs = [v.valueReference for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="extremes")
    fmu.instantiate(callbacks=callbacks)
    results = {}
    for v in params:
        lo = float(v.min) if v.min is not None else -math.inf
        hi = float(v.max) if v.max is not None else math.inf
        for x in sorted({c for c in (lo, hi, *CANDIDATES) if math.isfinite(c) and lo <= c <= hi}):
            key, before = f"{v.name}={x!r}", len(messages)
            fmu.reset()
            try:
                fmu.setupExperiment(startTime=0.0)
                fmu.enterInitializationMode()
                fmu.setReal([v.valueReference], [x])
                fmu.exitInitializationMode()
            except FMICallException:
                said = " ".join(messages[before:])
                results[key] = ["refused" if v.name in said else f"refused without naming it: {said[:300]}", []]
                continue
            outcome, values = "ran", []
            try:
                for k in range(200):
                    fmu.setReal(inputs, [1e-3 * math.sin(k / 10.0)] * len(inputs))
                    fmu.doStep(k * 1e-3, 1e-3)
                    values = fmu.getReal(outputs)
                    if not all(math.isfinite(y) for y in values):
                        outcome = f"non-finite outputs at step {k}, every call fmi2OK"
                        break
            except FMICallException:
                outcome = f"accepted, then step {k} failed: {' '.join(messages[before:])[-300:]}"
            results[key] = [outcome, values]
    print(json.dumps(results))


if __name__ == "__main__":
    main(sys.argv[1])
