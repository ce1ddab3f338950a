"""How fast the grey-box model identifies the hull (docs/training.md, "MPBE's model"): SGAC with
``model = "greybox"`` trains on the vessel FMU (the paper's hull) and on the twin with a second hull;
after episodes 1, 5 and 20 it prints each fitted parameter's relative error against the true hull;
last under a 10 % current, which the model does not have (it biases the fit).

    python experiments/greybox_identification.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fmu.vessel import PAPER_VESSEL, VesselParams  # noqa: E402
from rlfd.api import SGAC  # noqa: E402
from rlfd.envs import BerthingEnv  # noqa: E402

OTHER_HULL = VesselParams(m11=31.0, m22=52.0, m33=7.5, d11=6.5, d22=17.0, d33=2.2)  # tests/test_greybox.py's


def errors(fitted: VesselParams, true: VesselParams) -> str:
    return ", ".join(f"{k} {getattr(fitted, k) / v - 1:+.1e}" for k, v in true.as_dict().items())


def main() -> None:
    print("command: python experiments/greybox_identification.py")
    current = {"current": {"speed": 0.025, "direction_deg": 90.0}}  # 10 % of the top speed, across the berth
    for label, backend, hull, weather in (("paper hull, vessel FMU", "fmu", PAPER_VESSEL, None),
                                          ("second hull, twin", "twin", OTHER_HULL, None),
                                          ("paper hull, vessel FMU, 10 % current (not modelled)", "fmu", PAPER_VESSEL, current)):
        env = BerthingEnv(case=1, backend=backend, vessel=hull, limit_handling="governor", environment=weather)
        model = SGAC(env, seed=0, model="greybox")
        done = 0
        for target in (1, 5, 20):
            model.learn(target - done)
            done = target
            print(f"{label}, after {target:2d} episodes ({model.learner.model.fits} fits): "
                  f"{errors(model.learner.model.params, hull)}")


if __name__ == "__main__":
    main()
