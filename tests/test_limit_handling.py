"""How training keeps the operating limits (docs/conventions.md §2, ``limit_handling``): the rate
governor of the task core (``fmu.limits.govern``), in the env, in MPBE, in the exported FMU and ONNX
graph; and termination at a limit in training episodes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.errors import UserError
from fmu.limits import GOVERNOR_MARGIN, OperatingLimits, govern, yaw_disturbance_estimate
from fmu.twin import euler_step
from fmu.vessel import PAPER_VESSEL
from rlfd.cli import main
from rlfd.config import TrainConfig, make_config
from rlfd.envs import BerthingEnv
from rlfd.envs.factory import make_env
from rlfd.export.export import actor_to_fmu
from rlfd.export.onnx_graph import actor_to_onnx
from rlfd.export.policy import as_policy, governed, policy_numpy
from rlfd.networks.nets import make_actor
from rlfd.task import BerthTask

LIMITS = OperatingLimits()
CAP = GOVERNOR_MARGIN * LIMITS.yaw_rate


def random_states(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    low, high = np.array([-0.3, -0.1, -0.15, 0.0, 0.0, -7.0]), np.array([0.3, 0.1, 0.15, 10.0, 6.0, 7.0])
    return rng.uniform(low, high, size=(n, 6))


def spinning_actor(actor: torch.nn.Module | None = None, thrust: float = 5.0) -> torch.nn.Module:
    """``actor`` (a new one by default) made to ask always for the full yaw moment, and for full
    thrust unless ``thrust`` (the pre-tanh bias) is 0: it spins at ~13 deg/s ungoverned."""
    actor = make_actor() if actor is None else actor
    with torch.no_grad():
        for p in actor.parameters():
            p.zero_()
        actor[-2].bias.copy_(torch.tensor([thrust, 5.0]))  # tanh(5) = 0.9999
    return actor.eval()


# ---------------------------------------------------------------- the governor's rule


def test_the_governed_yaw_rate_of_the_next_state_stays_within_the_cap() -> None:
    states = random_states(4000, 1)
    actions = np.random.default_rng(2).uniform(-1, 1, size=(4000, 2))
    out = govern(states, actions, LIMITS)
    nxt = euler_step(states, out)  # eq. (5), the vessel FMU's step
    feasible = np.abs(states[:, 2]) <= CAP  # from within the cap the cap can always be held
    assert feasible.mean() > 0.5 and (~feasible).sum() > 100
    assert np.abs(nxt[feasible, 2]).max() <= CAP + 1e-12
    # from beyond the cap it brakes: the next |r| is never larger than ungoverned, and shrinks
    free = euler_step(states[~feasible], actions[~feasible])
    assert np.all(np.abs(nxt[~feasible, 2]) <= np.maximum(np.abs(free[:, 2]), CAP) + 1e-12)
    assert np.all(np.abs(nxt[~feasible, 2]) < np.abs(states[~feasible, 2]))
    np.testing.assert_array_equal(out[:, 0], actions[:, 0])  # the thrust passes
    assert np.all(np.abs(out) <= 1.0)
    np.testing.assert_array_equal(govern(states, out, LIMITS), out)  # idempotent
    changed = out[:, 1] != actions[:, 1]
    assert 0.2 < changed.mean() < 0.95  # it binds where it should, not everywhere
    inside = np.abs(euler_step(states, actions)[:, 2]) <= CAP
    np.testing.assert_array_equal(out[inside], actions[inside])  # an action that keeps the cap is untouched


def test_the_yaw_moment_estimate_recovers_a_constant_disturbance_and_lets_the_governor_hold_the_cap() -> None:
    """fmu.limits.yaw_disturbance_estimate is the residual of eq. (5): 0 in still water, the true tau_d_r
    under a constant one; given to govern it holds the cap under that disturbance, which the
    still-water governor does not."""
    states = random_states(4000, 3)
    actions = np.random.default_rng(4).uniform(-1, 1, size=(4000, 2))
    np.testing.assert_allclose(yaw_disturbance_estimate(states, actions[:, 1], euler_step(states, actions)), 0.0, atol=1e-12)
    moment = 0.3  # N m: about a 10 % cross current's yaw moment at speed
    disturbance = np.zeros((4000, 3))
    disturbance[:, 2] = moment
    nxt = euler_step(states, actions, disturbance=disturbance)
    np.testing.assert_allclose(yaw_disturbance_estimate(states, actions[:, 1], nxt), moment, atol=1e-12)
    feasible = np.abs(states[:, 2]) <= CAP
    held = euler_step(states, govern(states, actions, LIMITS, yaw_disturbance=moment), disturbance=disturbance)
    assert np.abs(held[feasible, 2]).max() <= CAP + 1e-12
    plain = euler_step(states, govern(states, actions, LIMITS), disturbance=disturbance)
    assert np.abs(plain[feasible, 2]).max() > CAP + 0.01  # the still-water prediction lets it through
    np.testing.assert_array_equal(govern(states, actions, LIMITS, yaw_disturbance=None), govern(states, actions, LIMITS))


def test_the_torch_governor_equals_the_numpy_one() -> None:
    states, actions = random_states(500, 3), np.random.default_rng(4).uniform(-1, 1, size=(500, 2))
    home = govern(states, actions, LIMITS)
    mirror = govern(torch.from_numpy(states), torch.from_numpy(actions), LIMITS).numpy()
    np.testing.assert_allclose(mirror, home, rtol=0, atol=1e-15)


# ---------------------------------------------------------------- the env and its settings


def full_rudder_episode(env: BerthingEnv) -> tuple[int, dict]:
    """Zero thrust, full yaw moment to the end of the episode: (steps, final info)."""
    env.reset(seed=0)
    info: dict = {}
    for _ in range(env.task.max_steps):
        _, _, terminated, truncated, info = env.step(np.array([0.0, 1.0]))
        if terminated or truncated:
            break
    return env.steps, info


def test_the_governed_env_keeps_a_full_rudder_within_the_limit() -> None:
    steps, info = full_rudder_episode(BerthingEnv(case=1, backend="twin", max_steps=40, limit_handling="governor"))
    assert info["limit_violations"] == 0 and info["max_yaw_rate"] == pytest.approx(math.degrees(CAP), rel=1e-9)
    assert steps == 40 and info["governed_actions"] > 30
    assert info["prev_action"][1] < 1.0  # the governed action is the applied (and observed) one
    steps, free = full_rudder_episode(BerthingEnv(case=1, backend="twin", max_steps=40))
    assert steps == 40 and free["limit_violations"] > 30 and free["governed_actions"] == 0


def test_terminate_ends_the_episode_at_the_first_state_beyond_a_limit() -> None:
    env = BerthingEnv(case=1, backend="twin", max_steps=40, limit_handling="terminate")
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(np.array([0.3, 1.0]))  # r_1 = 1/4.2 rad/s = 13.6 deg/s
    assert terminated and info["limit_violation"] and reward == env.task.termination_penalty
    assert info["success"] is False and info["berthed"] is False


def test_only_training_envs_terminate_and_every_env_of_a_governed_run_governs() -> None:
    term = make_config("sgac", backend="twin", limit_handling="terminate")
    assert make_env(term, training=True).limit_handling == "terminate"
    assert make_env(term).limit_handling == "none"  # tests run to the end and count the violations
    gov = make_config("sgac", backend="twin", limit_handling="governor", governor_margin=0.8)
    env = make_env(gov)
    assert env.limit_handling == "governor" and env.governor_margin == 0.8


def test_a_run_written_before_the_setting_existed_ran_without_handling(tmp_path: Path) -> None:
    data = make_config("sgac").to_dict()
    del data["limit_handling"], data["governor_margin"]
    (tmp_path / "config.json").write_text(json.dumps(data))
    assert TrainConfig.load(tmp_path / "config.json").limit_handling == "none"


@pytest.mark.parametrize("value", ["0", "1.5", "nan"])
def test_a_bad_governor_margin_is_one_line(tmp_path: Path, capsys, value: str) -> None:
    try:
        code = main(["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--episodes", "1", "--backend", "twin",
                     "--out", str(tmp_path / "run"), "--governor-margin", value])
    except SystemExit as stop:  # nan is no decimal number: the flag's type refuses it (fmu.parsing.float_flag)
        code = stop.code
    err = capsys.readouterr().err
    assert code == 2 and "--governor-margin" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_an_unknown_limit_handling_is_refused(capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["train", "--algo", "sgac", "--case", "1", "--seed", "0", "--out", "x", "--limit-handling", "brake"])
    assert exc.value.code == 2 and "invalid choice: 'brake'" in capsys.readouterr().err
    with pytest.raises(Exception, match="limit_handling"):
        BerthingEnv(case=1, backend="twin", limit_handling="brake")


def test_mpbe_plans_with_governed_actions() -> None:
    from fmu.harbor.harbor import paper_harbor
    from rlfd.algos import make_learner
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule

    cfg = make_config("sgac", model="known", limit_handling="governor", sigma=1.0)
    learner = make_learner(cfg, BerthTask(), harbor_rule(paper_harbor()), KnownModel())
    states = random_states(200, 5)
    labels = learner.mpbe.label(states, np.zeros((200, 2)))
    np.testing.assert_array_equal(govern(states, labels, LIMITS), labels)  # every label is a governed action
    assert np.abs(euler_step(states[np.abs(states[:, 2]) <= CAP], labels[np.abs(states[:, 2]) <= CAP])[:, 2]).max() <= CAP + 1e-12


# ---------------------------------------------------------------- the exported controller


@pytest.fixture(scope="module")
def governed_fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("governed")
    actor = spinning_actor()
    return {variant: actor_to_fmu(actor, BerthTask(), folder / f"{variant}.fmu", {"algorithm": "scripted"},
                                  feedthrough=variant == "feedthrough", governor=CAP)
            for variant in ("predictive", "feedthrough")} | {
        "free": actor_to_fmu(actor, BerthTask(), folder / "free.fmu", {"algorithm": "scripted"})}


@pytest.mark.parametrize("variant", ["predictive", "feedthrough"])
def test_the_governed_fmu_keeps_the_limit_in_berth_simulate(governed_fmus: dict[str, Path], tmp_path: Path, variant: str) -> None:
    outcomes = {}
    for name in (variant, "free"):
        out = tmp_path / f"{name}.csv"
        assert main(["simulate", "--case", "1", "--controller", str(governed_fmus[name]), "--steps", "30", "--out", str(out)]) == 0
        outcomes[name] = json.loads(out.with_suffix(".json").read_text())["outcome"]
    assert outcomes["free"]["limit_violations"] > 0 and outcomes["free"]["max_yaw_rate"] > 10.0
    assert outcomes[variant]["limit_violations"] == 0
    assert outcomes[variant]["max_yaw_rate"] <= math.degrees(CAP) + 1e-9


def test_the_governed_fmu_computes_the_documented_arithmetic(governed_fmus: dict[str, Path]) -> None:
    from fmpy import read_model_description

    from tests.test_controller_variants import jacobi_run

    torch.manual_seed(3)
    actor = make_actor().eval()
    path = actor_to_fmu(actor, BerthTask(), governed_fmus["free"].with_name("random.fmu"), feedthrough=True, governor=CAP)
    states = random_states(80, 6)
    outputs, previous = jacobi_run(path, states)
    expected = policy_numpy(as_policy(actor), BerthTask(), states, np.vstack([np.zeros(2), outputs[:-1]]), governor=CAP)
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)
    assert (np.abs(expected[:, 1] - np.clip(policy_numpy(as_policy(actor), BerthTask(), states, previous), -1, 1)[:, 1]) > 1e-6).any()
    parameters = {v.name: float(v.start) for v in read_model_description(str(path)).modelVariables if v.causality == "parameter"}
    assert parameters["yaw_rate_cap"] == CAP and parameters["governor_step"] == 1.0 and parameters["m33"] == PAPER_VESSEL.m33


def test_the_governed_onnx_graph_equals_the_governor(tmp_path: Path) -> None:
    onnxruntime = pytest.importorskip("onnxruntime")
    torch.manual_seed(4)
    actor = make_actor().eval()
    path = actor_to_onnx(actor, BerthTask(), tmp_path / "governed.onnx", {"algorithm": "random"}, governor=CAP)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    states = random_states(300, 7).astype(np.float32)
    prev = np.random.default_rng(8).uniform(-1, 1, size=(300, 2)).astype(np.float32)
    (got,) = session.run(None, {"state": states, "prev_action": prev})
    raw = np.clip(policy_numpy(as_policy(actor), BerthTask(), states.astype(np.float64), prev.astype(np.float64)), -1, 1)
    expected = governed(states.astype(np.float64), raw, CAP)
    assert (expected[:, 1] != raw[:, 1]).mean() > 0.1  # the governor binds in this sample
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-5)  # float32 graph against float64


def test_a_governed_run_exports_its_governor_and_its_fmu_flies_as_berth_eval(tmp_path: Path, capsys) -> None:
    """A governed run's FMU in berth simulate (FMUs only) follows the trajectory berth eval drives with
    the torch actor and the governed env, and holds the turn at the governor's cap."""
    from rlfd.api import TD3

    # a governed run whose actor asks for the full yaw moment and no thrust: it turns on the spot all episode
    model = TD3(BerthingEnv(case=3, backend="twin", limit_handling="governor"), seed=0)
    assert model.config.limit_handling == "governor"
    spinning_actor(model.learner.actor, thrust=0.0)
    run = model.save(tmp_path / "run")
    from fmu.fmi.annotations import read_provenance
    from fmu.trajectory import read_trajectory

    fmu = tmp_path / "c.fmu"
    assert main(["export", str(run), "--out", str(fmu)]) == 0
    provenance = read_provenance(fmu)
    assert provenance["limit_handling"] == "governor" and provenance["yaw_rate_cap"] == CAP
    assert main(["eval", str(run), "--traj-out", str(tmp_path / "eval")]) == 0
    assert main(["simulate", "--case", "3", "--controller", str(fmu), "--out", str(tmp_path / "fmu.csv")]) == 0
    capsys.readouterr()
    ours, theirs = read_trajectory(next((tmp_path / "eval").glob("*.csv"))), read_trajectory(tmp_path / "fmu.csv")
    n = min(len(ours), len(theirs))
    assert n == 151 and np.abs(ours["r"]).max() == pytest.approx(CAP)  # the governor held the turn at its cap
    for name in ("u", "v", "r", "X", "Y", "psi", "tau_r"):
        np.testing.assert_allclose(theirs[name][:n], ours[name][:n], atol=1e-4)
    assert np.abs(ours["r"]).max() <= CAP + 1e-9 and np.abs(theirs["r"]).max() <= CAP + 1e-9


# ---------------------------------------------------------------- the governor's estimate of the yaw moment


def spin_under(moment: float, estimate: bool) -> np.ndarray:
    """Yaw rates of 25 steps of a full-rudder, full-thrust governed env under a constant yaw moment (N m)."""
    env = BerthingEnv(case=3, backend="twin", limit_handling="governor", disturbance=[0.0, 0.0, moment],
                      governor_estimate=estimate)
    env.reset()
    rates = []
    for _ in range(25):
        env.step([1.0, 1.0])
        rates.append(env.state[2])
        if estimate:
            assert env.yaw_disturbance == pytest.approx(moment, abs=1e-12)
    return np.abs(rates)


def test_the_env_governor_with_the_estimate_holds_the_cap_under_a_constant_yaw_moment() -> None:
    """Without the estimate the governor's still-water prediction lets every step through by moment / m33;
    with it (from the second step, when there is a last step to explain) the cap holds."""
    moment = 0.3
    plain, estimated = spin_under(moment, False), spin_under(moment, True)
    assert plain.max() > CAP + 0.5 * moment / PAPER_VESSEL.m33
    assert estimated[1:].max() <= CAP + 1e-12 and estimated[-1] == pytest.approx(CAP, abs=1e-12)
    env = BerthingEnv(case=1, backend="twin", limit_handling="governor", governor_estimate=True)
    env.reset()
    assert env.yaw_disturbance is None  # nothing to explain before the first step
    env.step([0.5, 0.5])
    assert env.yaw_disturbance == pytest.approx(0.0, abs=1e-12)  # still water
    with pytest.raises(UserError, match="governor_estimate"):
        BerthingEnv(case=1, backend="twin", governor_estimate=True)


def test_the_estimate_needs_the_governor_in_the_settings(tmp_path: Path, capsys) -> None:
    code = main(["train", "--algo", "td3", "--case", "1", "--seed", "0", "--episodes", "1", "--backend", "twin",
                 "--out", str(tmp_path / "run"), "--limit-handling", "none", "--governor-estimate"])
    err = capsys.readouterr().err
    assert code == 2 and "--governor-estimate" in err and "limit_handling" in err and len(err.strip().splitlines()) == 1
    assert make_config("sgac", governor_estimate=True).governor_estimate


@pytest.mark.parametrize("command", ["eval", "robustness", "export"])
def test_the_estimate_on_a_run_without_the_governor_is_one_line(tmp_path: Path, capsys, command: str) -> None:
    run = tmp_path / "run"
    run.mkdir()
    make_config("td3", limit_handling="none").save(run / "config.json")
    extra = {"eval": [], "robustness": ["--out", str(tmp_path / "rob")], "export": ["--out", str(tmp_path / "c.fmu")]}
    from rlfd.runs.checkpoint import save_actor

    (run / "checkpoints").mkdir()
    save_actor(run / "checkpoints" / "actor_ep00001.pt", make_actor())  # each command reads the actor too
    code = main([command, str(run), *extra[command], "--governor-estimate"])
    err = capsys.readouterr().err
    assert code == 2 and "governor" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_mpbe_plans_with_the_envs_estimate() -> None:
    from fmu.harbor.harbor import paper_harbor
    from rlfd.algos import make_learner
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule

    cfg = make_config("sgac", model="known", limit_handling="governor", governor_estimate=True, sigma=1.0)
    learner = make_learner(cfg, BerthTask(), harbor_rule(paper_harbor()), KnownModel())
    states = random_states(200, 9)
    learner.see_yaw_disturbance(0.3)
    labels = learner.mpbe.label(states, np.zeros((200, 2)))
    np.testing.assert_array_equal(govern(states, labels, LIMITS, yaw_disturbance=0.3), labels)
    assert (govern(states, labels, LIMITS) != labels).any()  # the still-water governor would differ
    learner.see_yaw_disturbance(None)
    labels = learner.mpbe.label(states, np.zeros((200, 2)))
    np.testing.assert_array_equal(govern(states, labels, LIMITS), labels)


def test_training_hands_the_envs_estimate_to_mpbe() -> None:
    """The train loop gives MPBE's governor the env's estimate at every step (here a constant yaw moment)."""
    from rlfd.api import SGAC

    env = BerthingEnv(case=1, backend="twin", limit_handling="governor", governor_estimate=True,
                      disturbance=[0.0, 0.0, 0.2], max_steps=5)
    model = SGAC(env, seed=0, model="known", warmup_steps=3, batch_size=4)
    assert model.config.governor_estimate
    seen = []
    expert = model.learner.expert

    def watched(state, prev_action, obs=None):
        seen.append(model.learner.mpbe.governor.yaw_disturbance)
        return expert(state, prev_action, obs)

    model.learner.expert = watched
    model.learn(1)
    assert seen[0] is None and len(seen) == 5 and all(d == pytest.approx(0.2, abs=1e-12) for d in seen[1:])


@pytest.fixture(scope="module")
def estimating_fmus(tmp_path_factory: pytest.TempPathFactory) -> tuple[torch.nn.Module, dict[str, Path]]:
    folder = tmp_path_factory.mktemp("estimating")
    torch.manual_seed(5)
    actor = make_actor().eval()
    return actor, {variant: actor_to_fmu(actor, BerthTask(), folder / f"{variant}.fmu", {"algorithm": "random"},
                                         feedthrough=variant == "feedthrough", governor=CAP, governor_estimate=True)
                   for variant in ("predictive", "feedthrough")}


def last_step_estimates(states: np.ndarray, applied_tau_r: np.ndarray) -> np.ndarray:
    """fmu.limits.yaw_disturbance_estimate over each step into states[k] (0 for the first: none to explain)."""
    estimates = np.zeros(len(states))
    estimates[1:] = yaw_disturbance_estimate(states[:-1], applied_tau_r[:-1], states[1:])
    return estimates


@pytest.mark.parametrize("variant", ["feedthrough", "predictive"])
def test_the_fmus_governor_estimate_computes_the_documented_arithmetic(estimating_fmus, variant: str) -> None:
    """Driven in the Jacobi order with states whose steps no still-water model explains, the FMU's action is the
    task core's governor with fmu.limits.yaw_disturbance_estimate: the feedthrough variant's over the step into
    its inputs s_k; the predictive variant's over the step into s_k too, added to its eq. (5) prediction of s_k+1."""
    from fmu.fmi.annotations import read_provenance

    from tests.test_controller_variants import jacobi_run

    actor, fmus = estimating_fmus
    assert read_provenance(fmus[variant])["governor_estimate"] is True
    states = random_states(60, 10)
    outputs, previous = jacobi_run(fmus[variant], states)
    policy = as_policy(actor)
    if variant == "feedthrough":
        estimates = last_step_estimates(states, outputs[:, 1])
        expected = policy_numpy(policy, BerthTask(), states, np.vstack([np.zeros(2), outputs[:-1]]), CAP, estimates)
    else:
        estimates = last_step_estimates(states, previous[:, 1])
        disturbance = np.zeros((len(states), 3))
        disturbance[:, 2] = estimates
        predicted = euler_step(states, previous, disturbance=disturbance)
        expected = policy_numpy(policy, BerthTask(), predicted, previous, CAP, estimates)
    assert np.abs(estimates[1:]).min() > 1e-3  # every step but the first has a moment to explain
    np.testing.assert_allclose(outputs, expected, rtol=0, atol=1e-12)
    governed_at = predicted if variant == "predictive" else states
    prev = previous if variant == "predictive" else np.vstack([np.zeros(2), outputs[:-1]])
    ungoverned = np.clip(policy_numpy(policy, BerthTask(), governed_at, prev), -1, 1)
    still_water = policy_numpy(policy, BerthTask(), governed_at, prev, CAP)
    assert (np.abs(ungoverned[:, 1] - expected[:, 1]) > 1e-6).mean() > 0.2  # the governor binds
    assert (np.abs(still_water[:, 1] - expected[:, 1]) > 1e-6).mean() > 0.2  # and the estimate moves its cap


def test_the_fmus_last_step_travels_with_its_fmu_state_and_reset_clears_it(estimating_fmus) -> None:
    """The estimate's memory is FMU state: fmi2GetFMUstate/SetFMUstate (and serialize) restore it, so a
    step repeated from a saved state gives the same action; fmi2Reset forgets it, so the first action
    after a reset equals a fresh instance's."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from tests.test_controller_variants import _extracted

    actor, fmus = estimating_fmus
    path = fmus["feedthrough"]
    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    states = random_states(6, 14)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=_extracted(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="estimating")
    fmu.instantiate()

    def start() -> None:
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()

    def step(k: int, t: float) -> list[float]:
        fmu.setReal([vr[n] for n in ("u", "v", "r", "X", "Y", "psi")], list(states[k]))
        action = fmu.getReal([vr["tau_u"], vr["tau_r"]])
        fmu.doStep(currentCommunicationPoint=t, communicationStepSize=1.0)
        return action

    start()
    first = step(0, 0.0)
    step(1, 1.0)
    saved = fmu.serializeFMUstate(fmu.getFMUstate())
    after = [step(2, 2.0), step(3, 3.0)]
    fmu.setFMUstate(fmu.deSerializeFMUstate(saved))
    assert [step(2, 2.0), step(3, 3.0)] == after  # the remembered step came back with the state
    fmu.reset()
    start()
    fresh = policy_numpy(as_policy(actor), BerthTask(), states[3:4], np.zeros((1, 2)), CAP)[0]
    np.testing.assert_allclose(step(3, 0.0), fresh, rtol=0, atol=1e-12)  # no last step after a reset
    fmu.reset()
    start()
    assert step(0, 0.0) == first
    fmu.terminate()
    fmu.freeInstance()


def test_the_onnx_graph_takes_the_estimate_as_its_third_input(tmp_path: Path) -> None:
    onnxruntime = pytest.importorskip("onnxruntime")
    torch.manual_seed(6)
    actor = make_actor().eval()
    path = actor_to_onnx(actor, BerthTask(), tmp_path / "estimating.onnx", {"algorithm": "random"}, governor=CAP,
                         governor_estimate=True)
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["state", "prev_action", "yaw_disturbance"]
    states = random_states(300, 11).astype(np.float32)
    prev = np.random.default_rng(12).uniform(-1, 1, size=(300, 2)).astype(np.float32)
    moment = np.random.default_rng(13).uniform(-0.5, 0.5, size=300).astype(np.float32)
    (got,) = session.run(None, {"state": states, "prev_action": prev, "yaw_disturbance": moment})
    raw = np.clip(policy_numpy(as_policy(actor), BerthTask(), states.astype(np.float64), prev.astype(np.float64)), -1, 1)
    expected = governed(states.astype(np.float64), raw, CAP, moment.astype(np.float64))
    assert (np.abs(expected[:, 1] - governed(states.astype(np.float64), raw, CAP)[:, 1]) > 1e-3).mean() > 0.1
    np.testing.assert_allclose(got, expected, rtol=0, atol=2e-5)


SHIPPED_TD3 = Path(__file__).resolve().parents[1] / "docs/results/robustness/runs/randomised/td3_case1_seed0_ep700"


def test_berth_eval_and_export_turn_the_estimate_on_for_a_run_trained_without_it(tmp_path: Path, capsys) -> None:
    """A shipped randomised TD3 run (trained with the still-water governor) under a 10 % current from 45 deg:
    5 steps beyond the yaw-rate limit as trained, none with the estimate (docs/robustness.md)."""
    from fmu.fmi.annotations import read_provenance
    from rlfd.evaluation.robustness import TOP_SPEED, weather_spec

    spec = weather_spec(0.1 * TOP_SPEED, 45.0)
    results = {}
    for flag in ("--no-governor-estimate", "--governor-estimate"):
        assert main(["eval", str(SHIPPED_TD3), "--disturbance", spec, "--quiet", flag]) == 0
        results[flag] = json.loads(capsys.readouterr().out)
    assert results["--no-governor-estimate"]["limit_violations"] == 5
    assert results["--governor-estimate"]["limit_violations"] == 0 and results["--governor-estimate"]["max_yaw_rate"] < 5.0
    assert main(["export", str(SHIPPED_TD3), "--out", str(tmp_path / "c.fmu"), "--governor-estimate"]) == 0
    assert read_provenance(tmp_path / "c.fmu")["governor_estimate"] is True
    assert main(["export", str(SHIPPED_TD3), "--out", str(tmp_path / "plain.fmu")]) == 0
    assert read_provenance(tmp_path / "plain.fmu")["governor_estimate"] is False
    capsys.readouterr()


@pytest.mark.parametrize("fmi_version", ["2", "3"])
def test_the_estimating_feedthrough_fmu_flies_as_berth_eval_under_a_current(tmp_path: Path, capsys,
                                                                            fmi_version: str) -> None:
    """The same run and current: berth simulate with the exported feedthrough controller (FMUs only, either
    FMI face) follows berth eval's trajectory (torch actor, governed env with the estimate) and keeps the limits."""
    from fmu.trajectory import read_trajectory
    from rlfd.evaluation.robustness import TOP_SPEED, weather_spec

    spec = weather_spec(0.1 * TOP_SPEED, 45.0)
    fmu = tmp_path / "c.fmu"
    assert main(["export", str(SHIPPED_TD3), "--out", str(fmu), "--feedthrough", "--governor-estimate",
                 "--fmi-version", fmi_version]) == 0
    assert main(["eval", str(SHIPPED_TD3), "--disturbance", spec, "--governor-estimate", "--quiet",
                 "--traj-out", str(tmp_path / "eval")]) == 0
    assert main(["simulate", "--case", "1", "--controller", str(fmu), "--disturbance", spec,
                 "--out", str(tmp_path / "fmu.csv")]) == 0
    capsys.readouterr()
    outcome = json.loads((tmp_path / "fmu.json").read_text())["outcome"]
    assert outcome["limit_violations"] == 0 and outcome["max_yaw_rate"] < 5.0
    ours, theirs = read_trajectory(next((tmp_path / "eval").glob("*.csv"))), read_trajectory(tmp_path / "fmu.csv")
    n = min(len(ours), len(theirs))
    assert n > 100
    # the torch actor's float32 against the FMU's double, amplified where the turn switches at the cap: up to
    # 2e-4 here; the predictive variant (one step older estimate, no u and v disturbance in its prediction) or
    # the feedthrough one without the estimate part from this trajectory by 0.1 m and more
    for name in ("u", "v", "r", "X", "Y", "psi", "tau_r"):
        np.testing.assert_allclose(theirs[name][:n], ours[name][:n], atol=1e-3, err_msg=name)


def test_a_bounded_dual_variable_stops_at_its_bound() -> None:
    from fmu.harbor.harbor import paper_harbor
    from rlfd.algos import make_learner
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule

    cfg = make_config("sgac", lambda_max=1.002, zeta=1.0, batch_size=8, model="known")
    learner = make_learner(cfg, BerthTask(), harbor_rule(paper_harbor()), KnownModel())
    obs = torch.zeros(8, 9)
    far = torch.ones(8, 2)  # labels far from mu: D large, lambda would grow by ~zeta * D per step
    learner.dual_step(obs, far, None)
    assert learner.imitation_weight == 1.002
    unbounded = make_learner(make_config("sgac", zeta=1.0, batch_size=8, model="known"), BerthTask(),
                             harbor_rule(paper_harbor()), KnownModel())
    unbounded.dual_step(obs, far, None)
    assert unbounded.imitation_weight > 2.0


@pytest.mark.parametrize("torch_path", [False, True])
def test_cem_finds_sequences_at_least_as_good_as_random_shooting(torch_path: bool) -> None:
    from fmu.harbor.harbor import paper_harbor
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import MPBE, harbor_rule
    from rlfd.networks.nets import EnsembleCritic

    torch.manual_seed(0)
    actor, critic = make_actor(), EnsembleCritic(2)
    states = random_states(64, 9)
    states[:, 3:5] = np.random.default_rng(1).uniform([2, 1.5], [8, 4.5], (64, 2))  # inside the redundancy box
    prev = np.zeros((64, 2))
    if torch_path:
        states, prev = torch.from_numpy(states), torch.from_numpy(prev)
        actor, critic = actor.double(), critic.double()

    def plan(optimizer: str) -> tuple[np.ndarray, np.ndarray]:
        expert = MPBE(actor, critic, KnownModel(), BerthTask(), 0.9, 0.3, sequences=10, horizon=3,
                      terminates=harbor_rule(paper_harbor()), seed=5, optimizer=optimizer, iterations=4, elites=3)
        labels, best, _ = expert.plan(states, prev)
        return np.asarray(labels), np.asarray(best)

    shooting, shooting_best = plan("shooting")
    cem, cem_best = plan("cem")  # its first round is the same draw as random shooting's
    assert cem.shape == (64, 2) and np.all(np.abs(cem) <= 1.0)
    assert np.all(cem_best >= shooting_best)
    assert (cem_best > shooting_best + 1e-9).mean() > 0.5  # later rounds find better sequences
    np.testing.assert_array_equal(cem[cem_best == shooting_best], shooting[cem_best == shooting_best])


def test_berth_train_governs_by_default() -> None:
    assert make_config("sgac").limit_handling == make_config("td3").limit_handling == "governor"
    assert BerthingEnv(case=1, backend="twin").limit_handling == "none"  # the env alone is the plain task


@pytest.mark.parametrize("fmi_version", ["2", "3"])
@pytest.mark.parametrize("case", [1, 2, 3])
def test_the_shipped_governed_actors_berth_within_the_limits_with_fmus_only(tmp_path: Path, capsys, case: int,
                                                                           fmi_version: str) -> None:
    """examples/pretrained/sgac-governor-caseN (the best report seed of the results grid), exported
    with either FMI face: berth simulate --controller from its own case, no torch in the loop."""
    run = Path(__file__).resolve().parent.parent / "examples" / "pretrained" / f"sgac-governor-case{case}"
    assert main(["export", str(run), "--out", str(tmp_path / "ctrl.fmu"), "--fmi-version", fmi_version]) == 0
    assert main(["simulate", "--case", str(case), "--controller", str(tmp_path / "ctrl.fmu"),
                 "--out", str(tmp_path / "berth.csv")]) == 0
    capsys.readouterr()
    outcome = json.loads((tmp_path / "berth.json").read_text())["outcome"]
    assert outcome["success"] is True and outcome["berthed"] is True
    assert outcome["limit_violations"] == 0 and outcome["max_yaw_rate"] <= 5.0
