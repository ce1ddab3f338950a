"""Hardening of the FMU surfaces (issue 31, docs/reliability.md): a freed instance refuses every
call, integer parameters are range-checked, a built or cached FMU is checked before it is handed
out, ``berth fmu build --out`` creates its folder only with the FMU in it, and every FMU the
package builds runs in every role it can take, in FMI 2.0 and FMI 3.0.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rlfd.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _python(code: str, timeout: float = 120) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter with this checkout first on the path (a crash is its exit status)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, env=env,
                          timeout=timeout, cwd=ROOT)


# ---------------------------------------------------------------- 1. a freed instance refuses every call

FREED = """
    from fmu.errors import FMUError
    from fmu.models import build_vessel_fmu
    from fmu.runtime import FMU, FMUInstance
    from fmu.runtime3 import FMU3Instance
    import numpy as np

    fmu = FMU(build_vessel_fmu(fmi_version={version}))
    instance = (FMU3Instance if fmu.fmi_version == 3 else FMUInstance)(fmu)
    instance.setup(0.0)
    state = instance.get_state()
    data = instance.serialize(state)
    instance.free()
    calls = {{
        "setup": lambda: instance.setup(0.0),
        "reset": instance.reset,
        "terminate": instance.terminate,
        "set_value": lambda: instance.set_value("m11", 20.0),
        "get_value": lambda: instance.get_value("u"),
        "set_inputs": lambda: instance.set_inputs(np.zeros(len(instance.input_names))),
        "do_step": lambda: instance.do_step(0.0, 1.0),
        "get_outputs": instance.get_outputs,
        "get_state": instance.get_state,
        "set_state": lambda: instance.set_state(state),
        "free_state": lambda: instance.free_state(state),
        "serialize": lambda: instance.serialize(state),
        "deserialize": lambda: instance.deserialize(data),
    }}
    for name, call in calls.items():
        try:
            call()
        except FMUError as exc:
            assert "after free()" in str(exc), (name, str(exc))
        else:
            raise AssertionError(name + " did not raise")
    instance.free()  # a second free does nothing
    instance.free()
    print("all refused")
"""


@pytest.mark.parametrize("version", [2, 3])
def test_a_freed_instance_refuses_every_call_instead_of_crashing(version: int) -> None:
    result = _python(FREED.format(version=version))
    assert result.returncode == 0, f"exit {result.returncode}: {result.stderr[-2000:]}"
    assert "all refused" in result.stdout


# ---------------------------------------------------------------- the contract's check (docs/reliability.md)

def refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str], says: str) -> str:
    """berth ``argv`` run in ``folder``: exit 2, one line containing ``says``, no traceback, the folder as before."""
    from tests.test_bad_input import _snapshot

    before = _snapshot(folder)
    capsys.readouterr()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        status = main(argv)
    finally:
        os.chdir(cwd)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says in lines[0], lines[0]
    assert _snapshot(folder) == before, "the folder changed"
    return lines[0]


# ---------------------------------------------------------------- 2. integer parameters do not wrap

@pytest.mark.parametrize("seed", [4294967296, 2**31, -(2**31) - 1, 2**53 + 1])
def test_an_environment_fmus_seed_beyond_int32_is_refused_in_the_spec(seed: int, tmp_path: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The seed of the disturbance spec's FMU wrapped (4294967296 ran as seed 0, the sidecar said 4294967296)."""
    from fmu.models import build_environment_fmu

    spec = '{"fmu": "%s", "parameters": {"seed": %d, "gust_std": 1}}' % (build_environment_fmu(), seed)
    line = refused(["simulate", "--case", "1", "--steps", "3", "--disturbance", spec, "--out", "o.csv"], tmp_path,
                   capsys, "parameters.seed")
    assert "[-2147483648, 2147483647]" in line


@pytest.mark.parametrize("version", [2, 3])
def test_integer_parameters_are_range_checked_where_values_are_set(version: int) -> None:
    from fmu.errors import UserError
    from fmu.models import build_environment_fmu
    from fmu.runtime import FMUComponent

    component = FMUComponent(build_environment_fmu(fmi_version=version))
    try:
        for bad in (2**32, 2**31, -(2**31) - 1, 1e300):
            with pytest.raises(UserError, match=r"parameter 'seed' is (Integer|Int32) \(32 bits\).*outside"):
                component.setup(0.0, {"seed": bad}, {})
        with pytest.raises(UserError, match=r"parameter 'seed' is (Integer|Int32), got 2.5"):
            component.setup(0.0, {"seed": 2.5}, {})
        for good in (2**31 - 1, -(2**31), 7.0):
            component.setup(0.0, {"seed": good}, {})
            assert component.instance.get_value("seed") == int(good)
    finally:
        component.terminate()
