"""Base class of this project's pythonfmu slaves: FMI error semantics pythonfmu lacks.

* No exception reaches pythonfmu: there it becomes fmi2Fatal and destroys the
  instance.  Failures are logged (category logStatusError) and flagged through
  the Integer variable `fmu_error`, which the FMU's C (python_backend.c) turns into
  fmi2Error; a failed step returns False (the C maps it to fmi2Error).
* Parameters are declared from the subclass's tables (PARAM_SPECS: ParamSpec of each
  Real parameter, INTEGER_PARAMS: IntegerSpec, BOOLEAN_PARAMS: description); values set
  before initialisation are overrides on the defaults, checked at
  fmi2ExitInitializationMode; after initialisation they are fixed.
* The slave describes itself (`to_xml`): units, min/max and descriptions from those
  tables and VARIABLES (unit, description of every other variable), UnitDefinitions and
  ModelStructure/InitialUnknowns.
* FMU state: `_snapshot()` / `_restore()` of the subclass, with rollback when a
  restore fails, and unreadable serialized states refused.
* A step is a transaction (`_mark()` / `_rewind()`): one that fails, or that the host's
  Ctrl-C interrupts anywhere in it, leaves the state as it was.

pythonfmu finds the slave class with the regex `class X(Fmi2Slave):`, so slave
modules import this class *as* Fmi2Slave.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys


def ensure_numpy_path() -> None:
    """Let an interpreter started by a C host find numpy: the build's directories, unless IPMC_PYTHON names one."""
    try:
        import numpy  # noqa: F401
        return
    except ImportError:
        pass
    if os.environ.get("IPMC_PYTHON"):  # the user's choice of Python: its own paths only (the FMU's C says what fails)
        return
    # in an FMU this file is resources/ipmc_fmu_<tag>/fmu_src/slaves/guarded_slave.py;
    # the list is resources/python_paths.txt
    resources = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        with open(os.path.join(resources, "python_paths.txt"), encoding="utf-8") as fh:
            candidates = [line.strip() for line in fh if line.strip()]
    except OSError:
        candidates = []
    for path in candidates:
        if os.path.isdir(path) and path not in sys.path:
            sys.path.append(path)


ensure_numpy_path()

from xml.etree.ElementTree import Element, SubElement  # noqa: E402

from pythonfmu import Fmi2Causality, Fmi2Variability  # noqa: E402
from pythonfmu import Fmi2Slave as _PythonFmuSlave  # noqa: E402
from pythonfmu.enums import Fmi2Status  # noqa: E402
from pythonfmu.variables import Boolean, Integer, Real  # noqa: E402

# SI base-unit exponents (kg, m, s, A) of every unit used in an FMU interface.
BASE_UNITS = {
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "A": {"A": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "F": {"kg": -1, "m": -2, "s": 4, "A": 2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "kg/m3": {"kg": 1, "m": -3},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
    "m/A": {"m": 1, "A": -1},
    "m/s": {"m": 1, "s": -1},
    "V/Ohm": {"A": 1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
}
ERROR_DESCRIPTION = "nonzero after a failed call (the message is logged)"
# Value references from here up are the C back end's alone (not in the model description; the front refuses
# them from hosts): Real values it needs that are no variable, e.g. the strip length in force.
PRIVATE_VR_BASE = 0x7FFF0000
# the FMI call order's modes, numbered as python_backend.c reads them (the exchange's mode word)
MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED = range(4)


def _fmt(v: float) -> str:
    return repr(float(v))


def complete_description(root: Element, meta: dict) -> Element:
    """Add units, min/max, descriptions, UnitDefinitions and InitialUnknowns to pythonfmu's XML."""
    mv = root.find("ModelVariables")
    units_used = set()
    index_of = {}
    for idx, sv in enumerate(mv.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        index_of[name] = idx
        if name not in meta:
            continue
        unit, lo, hi, desc = meta[name]
        if desc:
            sv.set("description", desc)
        real, integer = sv.find("Real"), sv.find("Integer")
        if real is not None:
            if unit and unit != "1":
                real.set("unit", unit)
                units_used.add(unit)
            if lo is not None and lo != -float("inf"):
                real.set("min", _fmt(lo))
            if hi is not None and hi != float("inf"):
                real.set("max", _fmt(hi))
        if integer is not None:
            if lo is not None:
                integer.set("min", str(int(lo)))
            if hi is not None:
                integer.set("max", str(int(hi)))
    if units_used:  # UnitDefinitions come before DefaultExperiment/ModelVariables (schema order)
        ud = Element("UnitDefinitions")
        for u in sorted(units_used):
            SubElement(SubElement(ud, "Unit", name=u), "BaseUnit", {k: str(v) for k, v in BASE_UNITS[u].items()})
        children = list(root)
        pos = next(i for i, c in enumerate(children) if c.tag in ("TypeDefinitions", "LogCategories",
                                                                  "DefaultExperiment", "ModelVariables"))
        root.insert(pos, ud)
    ms = root.find("ModelStructure")
    for child in [c for c in ms if c.tag == "InitialUnknowns"]:
        ms.remove(child)
    unknowns = sorted(index_of[sv.get("name")] for sv in mv.findall("ScalarVariable")
                      if (sv.get("causality") == "output" and sv.get("initial") in (None, "approx", "calculated"))
                      or sv.get("causality") == "calculatedParameter")
    if unknowns:
        iu = SubElement(ms, "InitialUnknowns")
        for idx in unknowns:
            SubElement(iu, "Unknown", index=str(idx))
    return root


def _all_finite(obj) -> bool:
    """True if every number in a JSON-like tree is finite."""
    if isinstance(obj, float):
        return math.isfinite(obj)
    if isinstance(obj, dict):
        return all(_all_finite(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_all_finite(v) for v in obj)
    return True


class _Exchange:
    """ctypes views of the C back end's exchange block (python_backend.c's Exchange: int32 header, then arrays)."""

    def __init__(self, ctypes, base: int) -> None:
        words = (ctypes.c_int32 * 11).from_address(base)
        n_in, n_out, off_vr_in, off_vr_out, off_in, off_out = words[5:11]
        if not (0 <= n_in < 4096 and 0 <= n_out < 4096):
            raise ValueError("not an exchange block")
        self.valid = ctypes.c_int32.from_address(base + 4)
        self.pending = ctypes.c_int32.from_address(base + 8)
        self.hold = ctypes.c_int32.from_address(base + 12)
        self.mode = ctypes.c_int32.from_address(base + 16)
        self.vr_in = list((ctypes.c_uint32 * n_in).from_address(base + off_vr_in))
        self.vr_out = list((ctypes.c_uint32 * n_out).from_address(base + off_vr_out))
        self.inputs = (ctypes.c_double * n_in).from_address(base + off_in)
        self.outputs = (ctypes.c_double * n_out).from_address(base + off_out)


class GuardedSlave(_PythonFmuSlave):
    """pythonfmu slave that reports failures as FMI errors and never as exceptions."""

    PARAM_CLASS = None  # dataclass of the parameters (subclass sets it)
    PARAM_SPECS: dict = {}  # name -> models.parameters.ParamSpec of each Real parameter
    INTEGER_PARAMS: dict = {}  # name -> models.parameters.IntegerSpec
    BOOLEAN_PARAMS: dict = {}  # name -> description
    VARIABLES: dict = {}  # name -> (unit, description) of the inputs, outputs and locals
    # True: every Real input's setter only stores the value (it cannot refuse one), so the C may hold the
    # inputs set while stepping until the next step instead of calling Python for each set
    INPUTS_HELD = False

    def __init__(self, defaults: dict = None, **kwargs):
        super().__init__(**kwargs)
        self._defaults = dict(defaults or {})
        self._overrides: dict = {}
        self._initialized = False
        self._mode = MODE_INSTANTIATED  # the FMI call order's mode, kept in FMU states (the front follows it)
        self._error = 0
        self._cell, self._cell_parts, self._exchange = None, [], None
        # the setter is the C back end's alone (the front refuses hosts' sets of a local variable): see _attach_cell
        self.register_variable(Integer("fmu_error", causality=Fmi2Causality.local,
                                       variability=Fmi2Variability.discrete,
                                       description=ERROR_DESCRIPTION,
                                       getter=lambda: self._error, setter=self._attach_cell))

    # ---- failures ----

    CELL_ACK = 0x1ACC  # python_backend.c's FLAG_ACK

    def _attach_cell(self, half: int) -> None:
        """The C back end hands over the address of its error cell, low then high 32 bits; _fail then writes 1 there."""
        self._cell_parts.append(int(half) & 0xFFFFFFFF)
        if len(self._cell_parts) < 2:
            return
        low, high = self._cell_parts
        self._cell_parts = []
        try:
            import ctypes

            base = low | (high << 32)
            exchange = _Exchange(ctypes, base)
            cell = ctypes.c_int.from_address(base)
            exchange.hold.value = int(bool(self.INPUTS_HELD))
            cell.value = self.CELL_ACK
            self._cell, self._exchange = cell, exchange
        except Exception:  # noqa: BLE001 - no ctypes: the C polls fmu_error instead
            self._cell, self._exchange = None, None

    def _take_inputs(self) -> None:
        """Apply the inputs the C held since the last call (its fmi2SetReal while stepping)."""
        x = self._exchange
        if x is None or not x.pending.value:
            return
        for vr, value in zip(x.vr_in, x.inputs[:], strict=True):
            self.vars[vr].setter(value)
        x.pending.value = 0  # last: inputs an interrupt leaves half applied are applied again by the next call

    def _publish(self) -> None:
        """Write the Real outputs into the C's exchange, which then answers fmi2GetReal of them itself."""
        x = self._exchange
        if x is None:
            return
        try:
            getters = self.__dict__.get("_published_getters")
            if getters is None:
                real = self._real_getter_table()
                getters = self._published_getters = [real[vr] for vr in x.vr_out]
            x.outputs[:] = [g() for g in getters]  # ctypes converts (and refuses what is no number)
            x.valid.value = 1
        except Exception:  # noqa: BLE001 - not published: the C asks Python, which reports the failure
            x.valid.value = 0

    def _fail(self, message: str) -> None:
        self._error = 1
        if self._cell is not None:
            self._cell.value = 1
        self.log(message, Fmi2Status.error)

    def _warn(self, message: str) -> None:
        self.log(message, Fmi2Status.warning)

    def _guarded(self, what, fn, *args):
        try:
            return fn(*args)
        except Exception as err:  # noqa: BLE001 - never let pythonfmu see an exception
            self._fail(f"{what} failed: {err}")
            return None

    # ---- parameters ----

    def params(self):
        """The parameter set in force (after initialisation: the validated one)."""
        if self._initialized:
            return self._active
        return dataclasses.replace(self.PARAM_CLASS(), **{**self._defaults, **self._overrides})

    def register_parameters(self) -> None:
        """Register the parameters of PARAM_SPECS (Real), INTEGER_PARAMS and BOOLEAN_PARAMS."""
        fixed, par = Fmi2Variability.fixed, Fmi2Causality.parameter
        for name, spec in self.PARAM_SPECS.items():
            self.register_variable(Real(name, causality=par, variability=fixed, description=spec.description,
                                        getter=self._param_getter(name), setter=self._param_setter(name, float)))
        for name, spec in self.INTEGER_PARAMS.items():
            self.register_variable(Integer(name, causality=par, variability=fixed, description=spec.description,
                                           getter=self._param_getter(name), setter=self._param_setter(name, int)))
        for name, desc in self.BOOLEAN_PARAMS.items():
            self.register_variable(Boolean(name, causality=par, variability=fixed, description=desc,
                                           getter=self._param_getter(name), setter=self._param_setter(name, bool)))

    @classmethod
    def variable_meta(cls) -> dict:
        """name -> (unit, min, max, description) of every variable, from the class's tables."""
        meta = {name: (unit, None, None, desc) for name, (unit, desc) in cls.VARIABLES.items()}
        for name, spec in cls.PARAM_SPECS.items():
            lo = spec.lo if not spec.lo_open else None  # FMI min is inclusive; open bounds are checked at init
            meta[name] = (spec.unit, lo, spec.hi, spec.description + ("" if not spec.lo_open else f" (> {spec.lo:g})"))
        for name, spec in cls.INTEGER_PARAMS.items():
            meta[name] = ("", spec.lo, spec.hi, spec.description)
        meta["fmu_error"] = ("", None, None, ERROR_DESCRIPTION)
        return meta

    def to_xml(self, model_options: dict = dict()) -> Element:  # noqa: B006 - pythonfmu's signature
        """pythonfmu's model description, completed from the slave's own tables."""
        return complete_description(super().to_xml(model_options), self.variable_meta())

    def _param_getter(self, name):
        return lambda: getattr(self.params(), name)

    def _param_setter(self, name, conv):
        def setter(value):
            if self._initialized:
                self._warn(f"parameter {name} is fixed after initialisation; the change to {value!r} is ignored")
                return
            self._overrides[name] = conv(value)
        return setter

    # ---- life cycle (subclasses implement _initialise and _advance) ----

    def enter_initialization_mode(self):
        self._mode = MODE_INIT

    def exit_initialization_mode(self):
        self._error = 0
        try:
            p = self.params()
            p = p.validated()
            self._initialise(p)
        except Exception as err:  # noqa: BLE001
            self._fail(f"initialisation failed: {err}")
            return
        self._active = p
        self._initialized = True
        self._mode = MODE_STEP
        self._publish()

    def do_step(self, current_time: float, step_size: float) -> bool:
        # The host's Ctrl-C raises KeyboardInterrupt anywhere in this call where Python checks for signals when
        # the host is Python (one interpreter): the step is a transaction, so that an interrupted call either
        # fails with the state as it was or is not interrupted at all.  One that lands before the mark, or in the
        # inputs (applied again next time, since they stay pending until all are set), reaches the C, which
        # reports it.
        self._error = 0
        try:
            self._take_inputs()
        except Exception as err:  # noqa: BLE001
            self._fail(f"the inputs set before fmi2DoStep at t = {current_time!r} s could not be applied: {err}")
            return False
        if not self._initialized:
            self._fail("fmi2DoStep called before the FMU was initialised successfully")
            return False
        before = self._mark()
        try:
            self._advance(current_time, step_size)
            self._publish()
            return True
        except KeyboardInterrupt:  # the host's Ctrl-C: this step is abandoned, the instance stays usable
            self._roll_back(before)
            self._fail(f"step at t = {current_time!r} s with h = {step_size!r} s interrupted; the state is unchanged")
            raise  # on to the C, which reports the call failed and raises the Ctrl-C again for the host at its end
        except Exception as err:  # noqa: BLE001
            self._roll_back(before)
            self._fail(f"step at t = {current_time!r} s with h = {step_size!r} s failed: {err}")
            return False

    def _mark(self):
        """What _rewind needs to undo a step (default: a snapshot; a subclass may keep less)."""
        return self._snapshot()

    def _rewind(self, mark) -> None:
        """Undo the steps since _mark (default: restore the snapshot)."""
        self._restore(mark)

    def _roll_back(self, before) -> None:
        """The state of `before` (a _mark) restored and published, whatever Ctrl-Cs land meanwhile."""
        while True:
            try:
                self._rewind(before)
                self._publish()
                return
            except KeyboardInterrupt:  # a second Ctrl-C: the host still gets one, at the end of the call
                continue

    def terminate(self):
        self._mode = MODE_TERMINATED

    # ---- guarded FMI accessors ----

    def _real(self, name, causality, variability, **kw):
        """Register the Real variable `name`, described by its VARIABLES entry."""
        self.register_variable(Real(name, causality=causality, variability=variability,
                                    description=self.VARIABLES[name][1], **kw))

    def register_variable(self, var, nested: bool = True):
        self.__dict__.pop("_real_getters", None)  # rebuilt on the next read
        self.__dict__.pop("_published_getters", None)
        return super().register_variable(var, nested)

    def _private_reals(self) -> dict:
        """PRIVATE_VR_BASE + k -> getter of the values only the C back end reads (none by default)."""
        return {}

    def _real_getter_table(self) -> dict:
        """value reference -> getter of every Real variable and private value (built once)."""
        getters = self.__dict__.get("_real_getters")
        if getters is None:
            getters = {vr: v.getter for vr, v in self.vars.items() if isinstance(v, Real)}
            getters.update(self._private_reals())
            self._real_getters = getters
        return getters

    def get_real(self, vrs):
        # pythonfmu's get_real checks each variable's type on every read; a host recording every
        # output pays that per value and per step, so the getters are looked up once
        try:
            getters = self._real_getter_table()
            return [float(getters[vr]()) for vr in vrs]
        except KeyError as err:
            self._fail(f"fmi2GetReal: value reference {err} is not a Real variable of this FMU")
        except Exception as err:  # noqa: BLE001 - NaN makes the front return fmi2Error
            self._fail(f"fmi2GetReal failed: {err}")
        return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        self._guarded("fmi2SetReal", super().set_real, vrs, values)

    def set_integer(self, vrs, values):
        self._guarded("fmi2SetInteger", super().set_integer, vrs, values)

    def set_boolean(self, vrs, values):
        self._guarded("fmi2SetBoolean", super().set_boolean, vrs, values)

    def get_integer(self, vrs):
        out = self._guarded("fmi2GetInteger", super().get_integer, vrs)
        return out if out is not None else [0] * len(vrs)

    def get_boolean(self, vrs):
        out = self._guarded("fmi2GetBoolean", super().get_boolean, vrs)
        return out if out is not None else [False] * len(vrs)

    # ---- FMU state ----

    def _get_fmu_state(self):
        return {"overrides": dict(self._overrides), "initialized": self._initialized, "mode": self._mode,
                "model": self._snapshot() if self._initialized else None}

    def _set_fmu_state(self, state):
        self._error = 0
        before = self._get_fmu_state()
        try:
            if "invalid" in state:
                raise ValueError(state["invalid"])
            self._apply_state(state)
        except Exception as err:  # noqa: BLE001 - the front returns fmi2Error; nothing changed
            try:
                self._apply_state(before)
            except Exception as again:  # noqa: BLE001 - the state before cannot be rebuilt either
                self._initialized = False
                self._fail(f"fmi2SetFMUstate failed: {err}; the state before could not be rebuilt ({again}); "
                           f"the instance needs fmi2Reset or a valid state")
                return
            self._fail(f"fmi2SetFMUstate failed: {err}")
        if self._exchange is not None:
            self._exchange.mode.value = self._mode
        if self._initialized:
            self._publish()

    def _apply_state(self, state):
        initialized = bool(state["initialized"])
        mode = state.get("mode", MODE_STEP if initialized else MODE_INSTANTIATED)
        if mode not in ((MODE_STEP, MODE_TERMINATED) if initialized else (MODE_INSTANTIATED, MODE_INIT)):
            raise ValueError(f"the state's mode {mode!r} does not fit its initialised = {initialized}")
        self._overrides = dict(state["overrides"])
        self._initialized = False
        self._mode = mode
        if state["initialized"]:
            p = self.params().validated()
            self._initialise(p)
            self._active = p
            self._initialized = True
            self._restore(state["model"])

    # serialised layout: tag, SHA-256 of the JSON, the JSON; the model's numbers must be finite on the way in
    STATE_TAG = b"IPMC-PYSTATE-1\n"

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        import hashlib
        import json

        body = json.dumps(state, sort_keys=True).encode("utf-8")
        return GuardedSlave.STATE_TAG + hashlib.sha256(body).hexdigest().encode() + b"\n" + body

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        """The state, or {"invalid": reason} (refused by _set_fmu_state): tag, checksum and finite values checked."""
        import hashlib
        import json

        tag = GuardedSlave.STATE_TAG
        try:
            data = bytes(state)
            if not data.startswith(tag):
                return {"invalid": "serialized FMU state has no IPMC-PYSTATE-1 tag (another FMU or version?)"}
            digest, _, body = data[len(tag):].partition(b"\n")
            if hashlib.sha256(body).hexdigest().encode() != digest:
                return {"invalid": "serialized FMU state fails its checksum (truncated or altered)"}
            loaded = json.loads(body.decode("utf-8"))
            if not _all_finite(loaded.get("model")):  # parameters may be inf (e.g. 'never'); states may not
                return {"invalid": "serialized FMU state holds a non-finite state value"}
            return loaded
        except Exception as err:  # noqa: BLE001 - refused by _set_fmu_state
            return {"invalid": f"serialized FMU state is not readable: {err}"}
