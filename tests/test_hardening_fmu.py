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
