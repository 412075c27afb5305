"""What the README and `--help` say a default or a limit is, against the code that decides it."""
from __future__ import annotations

import re
import zipfile
from pathlib import Path

import pytest

from ipmc_fmu.controller.cli.main import SEED_MAX, check_arguments, parser
from ipmc_fmu.controller.control.mpc import COMMAND_STEPS_LITERATURE, R_DU, R_DU_LITERATURE, MPCConfig
from ipmc_fmu.controller.experiments.closed_loop import MAX_DURATION, MAX_HORIZON
from ipmc_fmu.controller.identification.fit import MAX_EVALUATIONS
from ipmc_fmu.models.experiments import CLOSED_LOOP, EXPERIMENTS, SINE_AMPLITUDE, SINE_FREQUENCY, STEP_HEIGHT, STEP_SIZE

ROOT = Path(__file__).resolve().parent.parent
README = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())  # one line: statements wrap
REQUIRED = {"simulate": ["--bench", "step"], "identify": ["x.csv"], "sweep": ["--samples", "1", "--spread", "r_0=0.1"]}


# what an option left unset means, as the code that reads it decides (checked in the test below)
UNSET = {"params": "Table 1", "guess": "Table 1", "workers": "one per core", "scheduler": "a LocalCluster",
         "system": "the bench", "columns": "time, V, i, y_tip, or t, u, current, y",
         "units": "SI, or the unit in the header, e.g. time_ms, i [mA]",
         "amplitude": f"{SINE_AMPLITUDE:g}", "frequency": f"{SINE_FREQUENCY:g}", "step_height": f"{STEP_HEIGHT:g}",
         "V_max": "the strip's V_max", **{k: f"{getattr(MPCConfig, k):g}" for k in ("du_max", "q", "q_v", "r_u")},
         "r_du": f"{R_DU:g}; {R_DU_LITERATURE:g} with a literature prediction model",
         "command_steps": f"1; {COMMAND_STEPS_LITERATURE} with a literature prediction model"}


def test_what_an_unset_option_means():
    import inspect

    from ipmc_fmu.controller.experiments import sweep
    from ipmc_fmu.models.params_file import TABLE_1_SOURCE, parameter_set

    assert parameter_set(None).source == TABLE_1_SOURCE and TABLE_1_SOURCE.startswith(UNSET["params"])
    assert "LocalCluster(n_workers=cluster.workers or os.cpu_count()" in inspect.getsource(sweep)
    assert "if cluster.scheduler" in inspect.getsource(sweep)
    from ipmc_fmu.controller.identification.lab_records import ALIASES, UNITS

    assert {ALIASES[n] for n in ("t", "u", "current", "y")} == {"time", "V", "i", "y_tip"}  # found without a map
    assert all(next(iter(u.values())) == 1.0 for u in UNITS.values())  # no unit stated: SI
    from ipmc_fmu.controller.cli.commands import run_settings
    from ipmc_fmu.controller.control import scenarios

    sine, step = scenarios.make("sine"), scenarios.make("step")  # what an unset shape runs
    assert (f"{sine.amplitude:g}", f"{sine.frequency:g}", f"{step.amplitude:g}") == (
        UNSET["amplitude"], UNSET["frequency"], UNSET["step_height"])
    settings = run_settings(_parsed("control"))  # an unset MPC limit or weight: the strip's, MPCConfig's
    assert settings.mpc.V_max == settings.strip().params().V_max
    assert all(f"{getattr(settings.mpc, k):g}" == UNSET[k] for k in ("du_max", "q", "q_v", "r_u"))
    assert settings.mpc.r_du is None  # resolved by the MPC for its prediction model:
    assert [settings.mpc.for_model(m).r_du for m in ("physics", "xiao", "kanno")] == [R_DU, R_DU_LITERATURE,
                                                                                      R_DU_LITERATURE]
    assert MPCConfig(r_du=0.01).for_model("xiao").r_du == 0.01  # one that is given stays
    assert settings.mpc.command_steps is None  # likewise the command's steps a sample
    assert [settings.mpc.for_model(m).command_steps for m in ("physics", "xiao")] == [1, COMMAND_STEPS_LITERATURE]
    assert MPCConfig(command_steps=2).for_model("xiao").command_steps == 2


def _commands():
    ap = parser()
    sub = next(a for a in ap._actions if a.dest == "command")
    return ap, sub.choices


def _parsed(name: str):
    """The arguments of a bare `ipmc NAME` (after check_arguments resolves what the parser leaves None)."""
    ap, _ = _commands()
    args = ap.parse_args([name, *REQUIRED.get(name, [])])
    check_arguments(args)
    return args


def _effective(name: str) -> dict:
    """The settings a bare `ipmc NAME` runs with."""
    return vars(_parsed(name))


def _duration_defaults(name: str) -> dict:
    if name == "simulate":
        return {e: EXPERIMENTS[e]["stop_time"] for e in EXPERIMENTS}
    return {s: CLOSED_LOOP[s]["stop_time"] for s in CLOSED_LOOP}


def test_every_default_the_help_states_is_the_one_that_runs():
    checked = 0
    _, commands = _commands()
    for name, sub in commands.items():
        effective = _effective(name)
        for action in sub._actions:
            text = " ".join((action.help or "").split())
            stated = re.findall(r"default: ([^)]*)\)", text)
            if not stated or "%(default)s" in text:
                continue  # argparse writes the parser's own default there
            if action.dest == "duration":  # the scenario's or experiment's own
                for what, seconds in _duration_defaults(name).items():
                    assert f"{seconds:g} s {what}" in stated[0], (name, text)
            elif action.dest == "dist":
                assert stated[0] == "./dist" and effective["dist"] == "dist", text
            elif effective[action.dest] is None:  # resolved where it is used: the default named as that code does
                assert stated[0] == UNSET[action.dest], (name, action.dest, text)
            else:
                value = effective[action.dest]
                assert re.search(rf"(^|\W){re.escape(f'{value:g}' if isinstance(value, float) else str(value))}"
                                 rf"(\W|$)", stated[0]), (name, action.dest, value, text)
            checked += 1
    assert checked >= 15  # scenario, controller, duration, horizon, sample time, model, plant, coupling, ...


@pytest.mark.parametrize("claim,value", [
    (r"the 171\.4 mV step, (\d+) s", "ipmc_stop"),
    (r"`--max-evaluations`, default (\d+) per stage", MAX_EVALUATIONS),
    (r"ClosedLoop_step\.ssp` \(([\d.]+) mm step", STEP_HEIGHT * 1e3),
    (r"ClosedLoop_step\.ssp` \([\d.]+ mm step, (\d+) s\)", CLOSED_LOOP["step"]["stop_time"]),
    (r"ClosedLoop_sine\.ssp` \(([\d.]+) mm,", SINE_AMPLITUDE * 1e3),
    (r"ClosedLoop_sine\.ssp` \([\d.]+ mm, ([\d.]+) Hz", SINE_FREQUENCY),
    (r"ClosedLoop_sine\.ssp` \([\d.]+ mm, [\d.]+ Hz, (\d+) s\)", CLOSED_LOOP["sine"]["stop_time"]),
    (r"`--stopTime=(\d+)` \(open-loop step\)", EXPERIMENTS["step"]["stop_time"]),
    (r"`--stopTime=(\d+)` \(sines\)", EXPERIMENTS["sine"]["stop_time"]),
    (r"`--stopTime=(\d+)` \(closed-loop step\)", CLOSED_LOOP["step"]["stop_time"]),
    (r"It samples at its own `Ts` \((\d+) ms\)", MPCConfig.Ts * 1e3),
    (r"MPC at (\d+) ms sample time", MPCConfig.Ts * 1e3),
    (r"horizon (\d+) = \d+ ms", MPCConfig.N),
    (r"horizon \d+ = (\d+) ms", MPCConfig.N * MPCConfig.Ts * 1e3),
    (r"run length \(0, (\d+)\] s", MAX_DURATION),
    (r"horizon \[1, (\d+)\]", MAX_HORIZON),
    (r"seed \[0, 2\^(\d+)-1\]", SEED_MAX.bit_length()),
    (r"a multiple of the (\d+) ms communication step", STEP_SIZE * 1e3),
    (r"(\d+) ms communication step", STEP_SIZE * 1e3),
])
def test_what_the_readme_states_is_what_the_code_does(claim, value, ipmc_fmu):
    if value == "ipmc_stop":  # the FMU's own default experiment, which `fmpy simulate` runs
        with zipfile.ZipFile(ipmc_fmu) as z:
            xml = z.read("modelDescription.xml").decode()
        value = float(re.search(r'<DefaultExperiment[^>]*stopTime="([^"]+)"', xml).group(1))
    found = re.findall(claim, README)
    assert found, f"the README no longer states {claim!r}"
    assert all(float(f) == pytest.approx(value) for f in found), (claim, found, value)
