"""The actor's width as a setting (``actor_hidden``, ``berth train --actor-hidden``): a wider SGAC actor trains,
evaluates, exports to FMI 2.0, FMI 3.0 and ONNX with the Python actor's actions, saves and loads through the API
and in sweeps; its default is the paper's 1 x 30, bit for bit; bad widths and a resume at another width are one
line; a checkpoint whose widths are not its config's is refused."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from fmu.errors import UserError
from fmu.task import BerthTask
from rlfd.cli import main
from rlfd.config import TrainConfig, make_config
from rlfd.networks.nets import actor_widths, make_actor

from refusals import assert_one_line

WIDE = (64, 64)
TOL = 1e-5  # as tests/test_export.py: the FMU's double network on float32 weights against torch's float32


def berth(capsys: pytest.CaptureFixture, *args: str) -> tuple[int, str]:
    """``berth ARGS`` in process: (exit status, stderr); argparse's refusals exit through SystemExit."""
    try:
        status = main(list(args))
    except SystemExit as exc:
        status = int(exc.code or 0)
    return status, capsys.readouterr().err


@pytest.fixture(scope="module")
def wide_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 2-episode SGAC run with --actor-hidden 64,64 (twin backend; the bare network, no governor, so that the
    closed loop compares the network itself)."""
    run = tmp_path_factory.mktemp("width") / "wide"
    status = main(["train", "--algo", "sgac", "--case", "1", "--episodes", "2", "--seed", "0", "--backend", "twin",
                   "--out", str(run), "--quiet", "--warmup-steps", "50", "--batch-size", "32", "--eval-every", "2",
                   "--checkpoint-every", "2", "--model-updates", "5", "--limit-handling", "none",
                   "--actor-hidden", "64,64"])
    assert status == 0
    return run


def run_actor(run: Path) -> torch.nn.Module:
    from rlfd.runs.checkpoint import load_actor

    return load_actor(run, TrainConfig.load(run / "config.json"))[0]


def test_the_default_is_the_papers_one_layer_of_30_and_old_configs_read_it() -> None:
    actor = make_actor()
    assert list(actor.state_dict()) == ["0.weight", "0.bias", "2.weight", "2.bias"]
    assert actor.state_dict()["0.weight"].shape == (30, 9) and actor_widths(actor.state_dict()) == (30,)
    old = json.loads((Path(__file__).parents[1] / "examples" / "pretrained" / "sgac-case1" / "config.json").read_text())
    assert "actor_hidden" not in old and TrainConfig.from_dict(old).actor_hidden == (30,)
    torch.manual_seed(4)
    a = make_actor(hidden=(30,)).state_dict()
    torch.manual_seed(4)
    b = torch.nn.Sequential(torch.nn.Linear(9, 30), torch.nn.ReLU(), torch.nn.Linear(30, 2), torch.nn.Tanh()).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in b)  # the same draws as the paper's network always made


def test_a_wide_run_records_its_widths_and_its_actor_has_them(wide_run: Path) -> None:
    assert json.loads((wide_run / "config.json").read_text())["actor_hidden"] == [64, 64]
    cfg = TrainConfig.load(wide_run / "config.json")
    assert cfg.actor_hidden == WIDE
    state = torch.load(wide_run / "checkpoints" / "last.pt", weights_only=True)["learner"]["actor"]
    assert list(state) == ["0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias"]
    assert actor_widths(state) == WIDE and state["4.weight"].shape == (2, 64)
    assert len((wide_run / "evaluations.csv").read_text().splitlines()) == 2


def test_the_wide_run_evaluates_and_exports_with_the_python_actors_actions(wide_run: Path, tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture) -> None:
    """berth eval; berth export to FMI 2.0 and 3.0, whose closed loop under berth simulate is the Python
    episode of the torch actor on the vessel FMU (as tests/test_export.py's closed loop); ONNX's actions."""
    from rlfd.envs.berthing import BerthingEnv
    from rlfd.envs.episode import run_episode
    from rlfd.export.policy import load_run

    assert berth(capsys, "eval", str(wide_run), "--episodes", "1", "--quiet")[0] == 0
    actor, task = run_actor(wide_run), load_run(wide_run).task
    env = BerthingEnv(case=1, backend="fmu", task=task)
    episode = run_episode(env, actor, record=True)
    env.close()
    for version in ("2", "3"):
        fmu = tmp_path / f"wide{version}.fmu"
        assert berth(capsys, "export", str(wide_run), "--out", str(fmu), "--fmi-version", version)[0] == 0
        traj = tmp_path / f"sim{version}.csv"
        assert berth(capsys, "simulate", "--case", "1", "--controller", str(fmu), "--out", str(traj))[0] == 0
        rows = list(csv.DictReader(traj.open()))
        assert len(rows) == len(episode.rows["time"])
        for name in ("u", "v", "r", "X", "Y", "psi", "tau_u", "tau_r"):
            got = np.array([float(r[name]) for r in rows])
            assert np.abs(got - np.array(episode.rows[name])).max() < 1e-4, (version, name)
    import onnxruntime

    from fmu.task import OBS_BOUND, observation

    onnx = tmp_path / "wide.onnx"
    assert berth(capsys, "export", str(wide_run), "--out", str(onnx))[0] == 0
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.normal(0, 0.3, (500, 3)), rng.uniform(0, 10, 500), rng.uniform(0, 6, 500),
                              rng.uniform(-4, 4, 500)])
    prev = rng.uniform(-1, 1, (500, 2))
    session = onnxruntime.InferenceSession(str(onnx), providers=["CPUExecutionProvider"])
    (got,) = session.run(["action"], {"state": states.astype(np.float32), "prev_action": prev.astype(np.float32)})
    obs = np.clip(observation(states, prev, task), -OBS_BOUND, OBS_BOUND).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    assert np.abs(got - expected).max() < TOL


def test_the_api_trains_a_wide_actor_and_saves_and_loads_it(wide_run: Path, tmp_path: Path) -> None:
    from rlfd.api import SGAC, Model
    from rlfd.envs import BerthingEnv

    model = SGAC(BerthingEnv(case=1, backend="twin"), seed=2, warmup_steps=50, batch_size=16, model_updates=5,
                 actor_hidden=[48]).learn(1)
    assert model.config.actor_hidden == (48,) and model.learner.actor[0].weight.shape == (48, 9)
    obs = np.linspace(-1, 1, 9)
    for target in (tmp_path / "m", tmp_path / "m.zip"):
        model.save(target)
        loaded = Model.load(target)
        assert loaded.config.actor_hidden == (48,)
        assert np.array_equal(loaded.predict(obs)[0], model.predict(obs)[0])
    slim = tmp_path / "slim"  # a berth train run kept with its newest actor snapshot alone (as examples/pretrained)
    shutil.copytree(wide_run, slim)
    (slim / "checkpoints" / "last.pt").unlink()
    with torch.no_grad():
        expected = run_actor(wide_run)(torch.from_numpy(obs.astype(np.float32))).numpy()
    assert np.array_equal(Model.load(slim).predict(obs)[0], expected)


def test_sweeps_take_a_toml_list_and_write_the_flag(tmp_path: Path) -> None:
    from rlfd.sweep.sweep import parse_override, parse_sweep

    text = 'algos = ["sgac", "td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\n[settings]\nactor_hidden = [256, 256]\n'
    runs = parse_sweep(text).runs
    assert {r.config().actor_hidden for r in runs} == {(256, 256)}
    assert runs[0].command()[-2:] == ["--actor-hidden", "256,256"]
    key, value = parse_override("settings.actor_hidden=[128]")
    assert {r.config().actor_hidden for r in parse_sweep(text, overrides={key: value}).runs} == {(128,)}
    for bad, says in (("[0]", "each width must be in [1, 4096]"), ('"256,256"', "must be a list of integers"),
                      ("[]", "must be 1 to 4 layer widths"), ("[1, 2, 3, 4, 5]", "must be 1 to 4 layer widths")):
        with pytest.raises(UserError, match=r"settings\.actor_hidden: " + says.replace("[", r"\[")):
            parse_sweep(text.replace("[256, 256]", bad))


@pytest.mark.parametrize("value", ["0", "5000", "1,2,3,4,5", "a,b", "", "64,,64", "-3", "1.5"])
def test_bad_widths_are_one_line_naming_the_flag(value: str, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    status, err = berth(capsys, "train", "--algo", "sgac", "--case", "1", "--episodes", "1", "--seed", "0",
                        "--backend", "twin", "--out", str(tmp_path / "run"), "--quiet", "--actor-hidden", value)
    assert_one_line(status, err, "--actor-hidden", not (tmp_path / "run").exists())


def test_a_resume_at_another_width_is_refused(wide_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "wide"
    shutil.copytree(wide_run, run)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    for other in ("30", "64"):
        status, err = berth(capsys, "train", "--algo", "sgac", "--case", "1", "--episodes", "3", "--seed", "0",
                            "--backend", "twin", "--out", str(run), "--quiet", "--resume", "--actor-hidden", other)
        line = assert_one_line(status, err, "--resume", {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before)
        assert "differs in actor_hidden" in line


def test_a_checkpoint_of_other_widths_than_its_config_is_refused(wide_run: Path, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture) -> None:
    """config.json without actor_hidden (an older run: 30) over a 64,64 checkpoint: eval, export, resume and
    Model.load each refuse in one line naming the checkpoint (the resume by the config the checkpoint stores)."""
    from rlfd.api import Model

    run = tmp_path / "edited"
    shutil.copytree(wide_run, run)
    config = json.loads((run / "config.json").read_text())
    del config["actor_hidden"]
    (run / "config.json").write_text(json.dumps(config))
    says = "the actor's hidden layers are 64,64 wide"
    for args, named in ((("eval", str(run), "--episodes", "1", "--quiet"), "actor_hidden 30"),
                        (("export", str(run), "--out", str(tmp_path / "c.fmu")), "actor_hidden 30"),
                        (("train", "--algo", "sgac", "--case", "1", "--episodes", "3", "--seed", "0", "--backend", "twin",
                          "--out", str(run), "--quiet", "--resume"), "actor_hidden (now [30], trained with [64, 64])")):
        line = assert_one_line(*berth(capsys, *args), "last.pt", not (tmp_path / "c.fmu").exists())
        assert (says in line or args[0] == "train") and named in line, line
    with pytest.raises(UserError, match=says):
        Model.load(run)
    (run / "checkpoints" / "last.pt").unlink()  # the newest snapshot instead
    with pytest.raises(UserError, match="actor_ep00002.pt: " + says):
        Model.load(run)
    assert_one_line(*berth(capsys, "eval", str(run), "--episodes", "1", "--quiet"), "actor_ep00002.pt: " + says, True)


@pytest.mark.parametrize("algo", ["td3", "sgac"])
def test_the_hand_derived_gradients_of_a_deeper_actor_are_autograds_bit_for_bit(algo: str) -> None:
    """rlfd.networks.nets.actor_forward / actor_grads over several hidden layers against loss.backward()."""
    from fmu.harbor.harbor import paper_harbor
    from fmu.task import observation
    from rlfd.algos import make_learner
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import harbor_rule

    task = BerthTask()
    start = np.array([0.0, 0.0, 0.0, 9.0, 5.0, 1.5 * np.pi])

    def build(fused: bool):
        cfg = make_config(algo, drop_foreign=True, backend="twin", batch_size=24, buffer_size=64, model="known",
                          zeta=0.1, actor_hidden=(20, 16, 12))
        lrn = make_learner(cfg, task, harbor_rule(paper_harbor()), KnownModel())
        lrn.fused = fused
        rng = np.random.default_rng(0)
        for buf in lrn.buffers.values():
            for _ in range(40):
                s, s2, prev, a = start + rng.normal(0, 0.1, 6), start + rng.normal(0, 0.1, 6), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
                buf.add(observation(s, prev, task), a, -1.0, observation(s2, a, task), False, s, prev, s2,
                        rng.uniform(-1, 1, 2) if buf.with_expert else None)
        return lrn

    fused, reference = build(True), build(False)
    assert fused.stock()
    for _ in range(6):
        fused.update()
        reference.update()
    for net in ("actor", "critic", "actor_target"):
        a, b = getattr(fused, net).parameters(), getattr(reference, net).parameters()
        assert all(torch.equal(x, y) for x, y in zip(a, b)), net
    assert fused.imitation_weight == reference.imitation_weight


def test_mpbes_c_rollout_plans_with_a_deeper_actor_as_numpy_does() -> None:
    """MPBE's C rollout (rlfd.mpbe.mpbe_kernel) takes the wider actor and labels as the numpy rollout does."""
    from rlfd.mpbe.dynamics import KnownModel
    from rlfd.mpbe.mpbe import MPBE
    from rlfd.networks.nets import EnsembleCritic

    torch.manual_seed(0)
    actor, critic, task = make_actor(hidden=(40, 24, 8)), EnsembleCritic(2), BerthTask()
    fast, slow = (MPBE(actor, critic, KnownModel(), task, 0.9, 0.3, seed=5, kernel=k, horizon=6, include_actor=True)
                  for k in (True, False))
    assert fast.kernel is not None and slow.kernel is None
    rng = np.random.default_rng(1)
    for _ in range(12):
        s = np.array([*rng.uniform(-0.3, 0.3, 3), rng.uniform(0.5, 9.5), rng.uniform(0.5, 5.5), rng.uniform(-7, 7)])
        prev = rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(fast.label(s[None], prev[None]), slow.label(s[None], prev[None]), rtol=0, atol=1e-12)


def test_a_sweep_over_widths_trains_skips_when_done_and_reports(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Two variants, the paper's actor and a wider one: each run's config.json records its widths, a second
    sweep finds both done (a config.json's list is the sweep's setting), and the results page is written."""
    file = tmp_path / "widths.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                    "[settings]\nwarmup_steps = 50\nbatch_size = 16\neval_every = 2\n"
                    "[variants.paper]\n[variants.wide]\nsettings = {actor_hidden = [32, 16]}\n")
    out = tmp_path / "out"
    assert main(["sweep", str(file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    widths = {p.parent.parent.name: json.loads(p.read_text())["actor_hidden"] for p in out.glob("*/*/config.json")}
    assert widths == {"paper": [30], "wide": [32, 16]}
    capsys.readouterr()
    assert main(["sweep", str(file), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    assert "0 trained, 2 already done" in capsys.readouterr().err
    page = tmp_path / "page.md"
    assert main(["sweep", str(file), "--report", str(out), "--out", str(page)]) == 0
    assert page.is_file() and "wide" in page.read_text()
