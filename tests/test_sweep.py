"""``berth sweep``: the grid of a sweep file, its one-line errors, and running it on local processes and
on a real (loopback-only) Ray instance, killed and started again, with a failing cell.

The runs are the CI copy of the results sweep: ``examples/sweeps/results.toml`` with fewer episodes,
one seed and case, the twin backend and small settings (``CI``): 5 runs, every learner.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fmu.errors import UserError
from rlfd.cli import main
from rlfd.sweep.sweep import load_sweep, parse_override, parse_sweep
from rlfd.sweep.sweep_state import finished, run_state, status_table

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "examples" / "sweeps" / "results.toml"  # the grid of docs/results.md
SHIPPED_GRID = ROOT / "examples" / "sweeps" / "results-3seeds.toml"  # the grid of docs/results-3seeds.md
SHIPPED = ROOT / "docs" / "results" / "runs"
CI = {"episodes": 3, "seeds": [0], "cases": [1], "backend": "twin", "variants.td3-2000.episodes": 4,
      "variants.td3-2000.seeds": [0], "variants.paper-mpddpg.seeds": [0], "variants.h3.cases": [1],
      "variants.h3-case3.seeds": [0],
      "settings.warmup_steps": 50, "settings.batch_size": 16, "settings.checkpoint_every": 1,
      "settings.eval_every": 2, "settings.model_updates": 10}
CI_FLAGS = [f"--set={k}={v!r}".replace("'", '"') if isinstance(v, str) else f"--set={k}={v}" for k, v in CI.items()]


def ci_sweep():
    return load_sweep(RESULTS, CI)


def rows(path: Path, drop: str = "wall_time") -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return [{k: v for k, v in row.items() if k != drop} for row in csv.DictReader(handle)]


def count_rows(path: Path) -> int:
    """Rows of a run's CSV now; 0 while it does not exist (a run that died before its first
    checkpoint starts again from episode 0, and its files are written anew)."""
    try:
        return len(rows(path))
    except FileNotFoundError:
        return 0


def same_runs(a: Path, b: Path, sweep) -> None:
    for run in sweep.runs:
        for name in ("metrics.csv", "evaluations.csv"):
            assert rows(a / run.run_dir / name) == rows(b / run.run_dir / name), f"{run.run_dir}/{name}"
        assert (a / run.run_dir / "config.json").read_text() == (b / run.run_dir / "config.json").read_text()


# ---- the grid and its errors ---------------------------------------------------------------------

def test_the_results_sweep_is_the_ten_seed_grid_within_the_limits() -> None:
    sweep = load_sweep(RESULTS)
    from collections import Counter

    count = Counter((r.label, r.episodes) for r in sweep.runs)
    h3 = "SGAC, MPBE horizon 3 (the defaults until 2026-12-22)"
    assert count == {("SGAC", 700): 30, ("TD3", 700): 30, ("MP-DDPG (plain)", 700): 15, ("MP-DDPG (SM & BC)", 700): 15,
                     ("TD3, 2000 episodes", 2000): 5, (h3, 700): 25,
                     ("SGAC, MPBE with CEM (the defaults from 2026-12-25)", 700): 30}
    assert {r.settings["limit_handling"] for r in sweep.runs} == {"governor"} and {r.backend for r in sweep.runs} == {"fmu"}
    assert {r.seed for r in sweep.runs} == set(range(10))  # the report seeds; tuning used 10-19
    from rlfd.sweep.sweep_report import CLAIM_VARIANTS

    # every run counts for the claims but the H = 3 comparison rows (SGAC before the horizon became 10) and the
    # report of the defaults chosen on the tuning seeds (CEM, a test every 10 episodes)
    assert {r.variant for r in sweep.runs} == set(CLAIM_VARIANTS) | {"h3", "h3-case3", "faster"}
    faster = {(r.settings["mpbe_optimizer"], r.settings["eval_every"]) for r in sweep.runs if r.variant == "faster"}
    assert faster == {("cem", 10)} and {r.settings["mpbe_optimizer"] for r in sweep.runs
                                         if r.variant != "faster" and r.algo != "td3"} == {"shooting"}
    assert {r.settings.get("horizon") for r in sweep.runs if r.variant.startswith("h3")} == {3}
    assert {r.settings.get("horizon", 10) for r in sweep.runs if not r.variant.startswith("h3")} == {10}


def test_the_shipped_results_grid_is_its_sweep_file() -> None:
    sweep = load_sweep(SHIPPED_GRID)
    assert len(sweep.runs) == 39 and {r.backend for r in sweep.runs} == {"fmu"}
    assert sorted(r.run_dir for r in sweep.runs) == sorted(p.name for p in SHIPPED.iterdir())
    assert {r.label for r in sweep.runs} == {"TD3", "MP-DDPG (plain)", "MP-DDPG (SM & BC)", "SGAC", "TD3, 2000 episodes"}
    before = sorted(p.relative_to(SHIPPED) for p in SHIPPED.rglob("*"))
    assert all(run_state(SHIPPED, r) == ("done", "") for r in sweep.runs)  # slim runs (no last.pt) are finished
    assert "39 runs: 39 done" in status_table(sweep, SHIPPED)
    assert sorted(p.relative_to(SHIPPED) for p in SHIPPED.rglob("*")) == before  # asking wrote nothing
    assert len(ci_sweep().runs) == 8


def test_a_reader_that_leaves_early_is_no_traceback(tmp_path: Path) -> None:
    """``berth sweep FILE --status DIR | head``: the table meets a pipe whose reader has left (here before
    berth even starts writing); berth exits quietly with the shell's code for it, not with a
    BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "rlfd.cli", "sweep", str(RESULTS), "--status", str(tmp_path)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    assert proc.stdout is not None
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and b"Traceback" not in err and b"BrokenPipe" not in err, err.decode()


def test_grid_expansion(tmp_path: Path) -> None:
    text = """
algos = ["sgac", "td3"]
cases = [1, 3]
seeds = {start = 2, stop = 8, step = 3}
episodes = 50
harbors = ["paper", "%s"]
[settings]
horizon = 5          # sgac's; td3 has no horizon and trains without it
batch_size = 32
[variants.base]
[variants.long]
algos = ["sgac"]
episodes = 90
label = "SGAC, {variant}"
settings = {lr = 5e-4}
""" % (ROOT / "examples" / "harbors" / "slip.json")
    sweep = parse_sweep(text, "g.toml")
    assert len(sweep.runs) == 2 * 2 * 2 * 2 + 1 * 2 * 2 * 2
    first = sweep.runs[0]
    assert (first.variant, first.algo, first.case, first.harbor_name, first.seed) == ("base", "sgac", 1, "paper", 2)
    assert first.run_dir == "base/paper/sgac-case1-seed2"  # several harbours: the default template names them
    assert first.settings == {"horizon": 5, "batch_size": 32} and first.label == "SGAC, base"
    td3 = next(r for r in sweep.runs if r.algo == "td3")
    assert td3.settings == {"batch_size": 32} and td3.config().batch_size == 32
    long = [r for r in sweep.runs if r.variant == "long"]
    assert {r.episodes for r in long} == {90} and long[0].settings["lr"] == 5e-4 and long[0].label == "SGAC, long"
    assert {r.seed for r in sweep.runs} == {2, 5}
    assert sweep.runs[0].command()[:4] == ["berth", "train", "--algo", "sgac"]
    one = parse_sweep('algos = ["td3"]\ncases = [2]\nseeds = [0]\nepisodes = 5\nrun_dir = "x/{algo}-{seed:02d}"', "o.toml")
    assert [r.run_dir for r in one.runs] == ["x/td3-00"] and one.runs[0].label == "TD3"
    key, value = parse_override("seeds={start = 0, stop = 10}")
    assert key == "seeds" and value == {"start": 0, "stop": 10}
    assert len(load_sweep(SHIPPED_GRID, {"seeds": value}).runs) == 130



def test_a_preset_pins_its_settings_under_the_files_own() -> None:
    """``preset`` names a set of settings (rlfd.config.PRESETS) that each run gets explicitly, so a sweep
    that relies on them still names the same runs when a default changes; the file's settings go over it,
    a variant's ``preset = ""`` drops the top-level one, and TD3 (no MPBE) gets nothing from it."""
    from rlfd.config import PRESETS

    sweep = parse_sweep('algos = ["sgac", "td3"]\ncases = [1]\nseeds = [0]\nepisodes = 5\npreset = "paper"\n'
                        '[variants.paper]\n[variants.m30]\nsettings = {sequences = 30}\n[variants.own]\npreset = ""\n'
                        'algos = ["sgac"]\n', "p.toml")
    by = {(r.variant, r.algo): r for r in sweep.runs}
    assert by["paper", "sgac"].settings == PRESETS["paper"]
    assert by["m30", "sgac"].settings == {**PRESETS["paper"], "sequences": 30}
    assert by["paper", "td3"].settings == {} and by["own", "sgac"].settings == {}
    assert by["paper", "sgac"].config().sequences == PRESETS["paper"]["sequences"]
    assert "--sequences" in by["paper", "sgac"].command()  # the reproducing command names the pinned values


BASE = 'algos = ["sgac", "td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 5\n'
BAD = [
    ("nonsense = 1\n" + BASE, "nonsense: unknown key"),
    (BASE + "[variants.a]\nepisode = 3\n", "variants.a.episode: unknown key"),
    (BASE.replace("episodes = 5", 'episodes = "many"'), "episodes: must be an integer >= 1, got 'many'"),
    (BASE.replace('"td3"', '"ppo"'), "algos[1]: must be one of sgac, mpddpg, mpddpg-smbc, td3, got 'ppo'"),
    (BASE + "[settings]\nhorzion = 5\n", "settings.horzion: is not a setting of any learner"),
    (BASE + "[variants.t]\nalgos = [\"td3\"]\nsettings = {horizon = 5}\n",
     "variants.t.settings.horizon: is a setting of sgac, mpddpg, mpddpg-smbc, not of td3"),
    (BASE + "[settings]\nbatch_size = 2.5\n", "settings.batch_size: must be an integer, got 2.5"),
    (BASE + "[settings]\nseed = 3\n", "settings.seed: is a key of the grid, not a setting"),
    (BASE.replace("seeds = [0, 1]", "seeds = []"), "seeds: is empty"),
    (BASE.replace("seeds = [0, 1]", "seeds = {start = 3, stop = 3}"), "seeds: is empty"),
    (BASE.replace("seeds = [0, 1]", "seeds = {start = 3}"), "seeds: a range needs stop"),
    (BASE.replace("seeds = [0, 1]", "seeds = [0, 0]"), "seeds: names 0 twice"),
    (BASE.replace("cases = [1]", "cases = [4]"), "cases[0]: case 4 is not a start of the paper harbour"),
    (BASE + 'harbors = ["nowhere.json"]\n', "harbors[0]: nowhere.json: no such harbour file"),
    (BASE + 'run_dir = "{algo}-case{case}"\n', "run_dir: gives 'sgac-case1' to two runs"),
    (BASE + 'run_dir = "{algo}/{learner}"\n', "run_dir: unknown placeholder {learner}"),
    (BASE + 'run_dir = "../{algo}-{seed}"\n', "run_dir: gives '../sgac-0': a run directory must be a relative path"),
    (BASE + 'run_dir = "a\\u0000b/{algo}-{seed}"\n', "holds a path separator or NUL: a name, not a path"),
    (BASE + 'run_dir = "%s/{algo}-{seed}"\n' % ("a" * 201), "is 201 bytes, more than 200"),
    (BASE + 'run_dir = "{algo}-{seed:01000000000d}"\n', "run_dir: the format {seed:01000000000d} is too wide"),
    (BASE + "[variants]\n", "variants: is empty"),
    (BASE + '[variants."a b"]\n', "variants.a b: a variant's name must be"),
    ('algos = ["td3"]\nseeds = [0]\nepisodes = 5\n', "variants.default.cases: is missing"),
    (BASE + "episodes = 6\n", "not a valid TOML file"),
    (BASE + 'preset = "fast"\n', "preset: must be one of paper (or \"\", none), got 'fast'"),
    (BASE + "[variants.a]\npreset = [1]\n", "variants.a.preset: must be one of paper"),
]


@pytest.mark.parametrize("text,expected", BAD, ids=[b[1][:40] for b in BAD])
def test_a_bad_sweep_file_is_one_line_naming_the_key(text: str, expected: str) -> None:
    with pytest.raises(UserError) as info:
        parse_sweep(text, "bad.toml")
    message = str(info.value)
    assert message.startswith("bad.toml: ") and expected in message and "\n" not in message, message


def test_the_command_line_reports_a_bad_file_in_one_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(BASE + "[settings]\nlr = -1.0\n")
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err == "berth sweep: error: bad.toml: settings.lr: must be > 0\n"
    assert main(["sweep", str(bad), "--out", str(tmp_path / "out"), "--workers", "0", "--set", "settings.lr=1e-3"]) == 2
    assert capsys.readouterr().err == "berth sweep: error: --workers: must be >= 1\n"
    assert not (tmp_path / "out").exists()


# ---- running it ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The CI sweep, uninterrupted, on the local pool with 2 workers."""
    from rlfd.sweep.sweep_run import run_sweep

    out = tmp_path_factory.mktemp("reference")
    outcomes = run_sweep(ci_sweep(), out, workers=2, progress=False)
    assert [o.status for o in outcomes] == ["done"] * 8, [o.reason for o in outcomes]
    return out


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, _node_ip_address="127.0.0.1", include_dashboard=False, log_to_driver=False,
             configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.parametrize("storage", [True, False], ids=["storage", "shared-disk"])
def test_ray_gives_the_runs_of_the_local_pool(ray_cluster, reference: Path, tmp_path: Path, storage: bool) -> None:
    from rlfd.sweep.sweep_run import run_sweep

    sweep = ci_sweep()
    out = tmp_path / "ray"
    outcomes = run_sweep(sweep, out, ray_address="auto", storage=tmp_path / "storage" if storage else None,
                         progress=False)
    assert [o.status for o in outcomes] == ["done"] * 8, [o.reason for o in outcomes]
    same_runs(reference, out, sweep)
    if storage:  # the nodes' copies are in storage, the driver's in out
        same_runs(reference, tmp_path / "storage", sweep)
    assert [o.status for o in run_sweep(sweep, out, ray_address="auto", progress=False)] == ["skipped"] * 8


def sweep_process(out: Path, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rlfd.cli", "sweep", str(RESULTS), "--out", str(out), "--workers", "2",
                             "--quiet", *CI_FLAGS], env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_a_killed_sweep_started_again_gives_the_same_runs(reference: Path, tmp_path: Path) -> None:
    sweep, out = ci_sweep(), tmp_path / "killed"
    # 1. every training process kills itself (SIGKILL) at its 120th step, after its first checkpoint:
    #    the sweep records each as failed and goes on with the others
    proc = sweep_process(out, {"USV_BERTHING_FAULT": "step=120"})
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    states = [run_state(out, r) for r in sweep.runs]
    killed = [s == "failed" and "the training process died (killed by signal 9 (SIGKILL))" in d for s, d in states]
    assert sum(killed) >= 3 and all(k or s == "done" for k, (s, _) in zip(killed, states)), states
    assert "failed: paper/sgac_case1_seed0_ep3: the training process died (killed by signal 9" in err
    # 2. the sweep itself is killed, its whole process group, while it trains
    proc = sweep_process(out)
    start = {r.run_dir: count_rows(out / r.run_dir / "metrics.csv") for r in sweep.runs}
    deadline = time.time() + 90
    while time.time() < deadline and proc.poll() is None:
        if any(count_rows(out / r.run_dir / "metrics.csv") > start[r.run_dir] for r in sweep.runs):
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep ended before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not all(finished(out / r.run_dir, r.episodes) for r in sweep.runs)
    # 3. started again, it finishes: the same numbers as the sweep that was never interrupted
    proc = sweep_process(out)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    same_runs(reference, out, sweep)
    assert "8 runs: 8 done" in status_table(sweep, out)


def _lock_free(run_dir: Path, timeout: float = 15.0) -> bool:
    """The run directory's lock can be taken within ``timeout``: no training process holds it."""
    from fmu.files import DirectoryLock

    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            DirectoryLock(run_dir).acquire().release()
            return True
        except UserError:
            time.sleep(0.1)
    return False


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_no_training_process_outlives_its_sweep(tmp_path: Path, how: signal.Signals) -> None:
    """kill (SIGTERM) stops the workers like Ctrl-C; kill -9 of the driver alone takes them with it
    (Linux: PR_SET_PDEATHSIG). Either way no run is left training unwatched or locked."""
    file = tmp_path / "long.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 500\nbackend = "twin"\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "rlfd.cli", "sweep", str(file), "--out", str(out), "--workers", "2",
                             "--quiet"], env={**os.environ, "OMP_NUM_THREADS": "1"}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    metrics = [out / "default" / f"td3-case1-seed{seed}" / "metrics.csv" for seed in (0, 1)]
    deadline = time.time() + 90
    while time.time() < deadline and not all(m.is_file() for m in metrics):
        time.sleep(0.05)
    assert proc.poll() is None and all(m.is_file() for m in metrics), "the runs did not start"
    os.kill(proc.pid, how)  # the driver only, not its process group
    proc.communicate(timeout=60)
    for m in metrics:
        assert _lock_free(m.parent), f"{m.parent}: still locked by a training process"
    # stopped by the user, the runs are interrupted (resumed by the next sweep), not failed
    states = [run_state(out, r) for r in load_sweep(file).runs]
    assert [s for s, _ in states] == ["interrupted", "interrupted"], states


def test_a_failing_run_does_not_stop_the_others(tmp_path: Path, capsys) -> None:
    file = tmp_path / "two.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0, 1]\nepisodes = 2\nbackend = "twin"\n'
                    "[settings]\nwarmup_steps = 50\nbatch_size = 16\n")
    out = tmp_path / "out"
    (out / "default" / "td3-case1-seed1").mkdir(parents=True)
    (out / "default" / "td3-case1-seed1" / "notes.txt").write_text("someone else's file\n")
    assert main(["sweep", str(file), "--out", str(out), "--workers", "2", "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "1 trained, 0 already done, 1 failed" in err
    assert "failed: default/td3-case1-seed1: " in err and "exists and is not empty" in err
    assert main(["sweep", str(file), "--status", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| default/td3-case1-seed0 | default | td3 | 1 | 0 | 2 | done |  |" in table
    assert "| default/td3-case1-seed1 | default | td3 | 1 | 1 | 2 | failed | " in table and "exists and is not empty" in table
    assert (out / "default" / "td3-case1-seed1" / "notes.txt").is_file()  # nothing of the user's is removed


def test_shipped_slim_runs_are_finished_and_keep_their_actor(reference: Path, tmp_path: Path) -> None:
    """scripts/ship_runs.py: the copies hold no replay buffer, count as finished, and their actor is the
    trained one, so eval, robustness and export work on a shipped results grid."""
    import importlib.util

    import torch

    from rlfd.runs.checkpoint import final_actor_state
    from rlfd.sweep.sweep_run import run_sweep

    spec = importlib.util.spec_from_file_location("ship_runs", ROOT / "scripts" / "ship_runs.py")
    ship_runs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship_runs)
    sweep = ci_sweep()
    assert ship_runs.ship(RESULTS, reference, tmp_path / "slim", CI) == (8, 0)
    for run in sweep.runs:
        slim = tmp_path / "slim" / run.run_dir
        assert not (slim / "checkpoints" / "last.pt").exists()
        assert [p.name for p in (slim / "checkpoints").iterdir()] == [f"actor_ep{run.episodes:05d}.pt"]
        _, trained, _ = final_actor_state(reference / run.run_dir)
        _, shipped, episode = final_actor_state(slim)
        assert episode == run.episodes
        assert all(torch.equal(trained[k], shipped[k]) for k in trained)
    assert [o.status for o in run_sweep(sweep, tmp_path / "slim", workers=1, progress=False)] == ["skipped"] * 8


def test_the_best_report_seed_is_shipped_as_the_example_of_its_case(tmp_path: Path) -> None:
    """scripts/ship_best_actors.py on the shipped results grid: per case the seed that is best by the
    rule (final success, then successes over the last 4 tests, then the smaller final error, read here
    from each run's evaluations.csv), copied slim with a COMMAND that trains it again."""
    import csv
    import importlib.util
    import shlex

    spec = importlib.util.spec_from_file_location("ship_best_actors", ROOT / "scripts" / "ship_best_actors.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    grid = ROOT / "docs" / "results" / "grid"
    line = module.ship_case(RESULTS, grid, "paper", "sgac", 1, tmp_path)
    runs = sorted(grid.glob("paper/sgac_case1_seed*_ep700"))
    assert len(runs) == 10

    def key(run: Path) -> tuple[float, float, float]:
        rows = list(csv.DictReader((run / "evaluations.csv").open()))
        return (float(rows[-1]["success"]), sum(float(r["success"]) for r in rows[-4:]), -float(rows[-1]["final_distance"]))

    best = max(runs, key=key)
    seed = int(best.name.split("seed")[1].split("_")[0])
    shipped = tmp_path / "sgac-governor-case1"
    assert f"seed {seed} " in line and (shipped / "checkpoints" / "actor_ep00700.pt").is_file()
    assert (shipped / "metrics.csv").read_bytes() == (best / "metrics.csv").read_bytes()
    command = shlex.split((shipped / "COMMAND").read_text())
    assert command[:2] == ["berth", "train"] and command[command.index("--seed") + 1] == str(seed)
    assert command[command.index("--case") + 1] == "1" and "--horizon" not in command
    # the shipped example of the repository is this seed's run
    assert ((ROOT / "examples" / "pretrained" / "sgac-governor-case1" / "metrics.csv").read_bytes()
            == (best / "metrics.csv").read_bytes())


@pytest.mark.parametrize("path", sorted((ROOT / "examples" / "sweeps").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_sweep_names_its_mpbe_settings(path: Path) -> None:
    """The MPBE settings a default change may move (issue 29's choice of optimiser and model) are named in
    every run of a shipped sweep file, by a preset or its own settings, so its runs stay the runs it names."""
    from rlfd.config import PRESETS

    loose = sorted({r.variant for r in load_sweep(path).runs
                    if r.algo != "td3" and not set(PRESETS["paper"]) <= set(r.settings)})
    assert not loose, f"{path.name}: variants {loose} leave MPBE's settings to the defaults"


def test_variant_trains_only_the_named_variants_runs(tmp_path: Path, capsys) -> None:
    file = tmp_path / "two.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                    "[settings]\nwarmup_steps = 50\nbatch_size = 16\neval_every = 1\n"
                    '[variants.a]\nlabel = "a"\n[variants.b]\nlabel = "b"\nsettings = {sigma = 0.2}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(file), "--out", str(out), "--variant", "nope"]) == 2
    assert capsys.readouterr().err == "berth sweep: error: --variant: nope: not a variant of two.toml (it has a, b)\n"
    assert not out.exists()
    assert main(["sweep", str(file), "--out", str(out), "--variant", "b", "--quiet"]) == 0
    assert "berth sweep: 1 run: 1 trained" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["b"]
    assert main(["sweep", str(file), "--status", str(out), "--variant", "a"]) == 0
    table = capsys.readouterr().out
    assert "| a/td3-case1-seed0 | a | td3 | 1 | 0 | 2 | missing |  |" in table and "b/" not in table
    assert len(load_sweep(file).only(["a", "b"]).runs) == 2 and load_sweep(file).only([]) == load_sweep(file)
    page = tmp_path / "page.md"
    assert main(["sweep", str(file), "--report", str(out), "--out", str(page), "--variant", "b"]) == 0
    text = page.read_text()
    assert f"Generated by `berth sweep {file} --variant=b --report`" in text  # the line that writes it again
    assert "one row per test of the deterministic actor (every episode and at the end)" in text


def test_a_report_of_runs_from_the_approach_region_heads_them_so_not_case_1(tmp_path: Path) -> None:
    file = tmp_path / "s.toml"
    file.write_text('algos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
                    '[settings]\nstarts = "approach"\nwarmup_steps = 50\nbatch_size = 16\n')
    runs, page = tmp_path / "runs", tmp_path / "page.md"
    assert main(["sweep", str(file), "--out", str(runs), "--quiet"]) == 0
    assert main(["sweep", str(file), "--report", str(runs), "--out", str(page)]) == 0
    text = page.read_text()
    assert "### the approach region, td3 (2 episodes, backend twin)" in text and "case 1" not in text.split("## How")[0]
