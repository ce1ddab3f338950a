"""The second hostile pass over the surfaces of the first (issue 31, docs/reliability.md): each test
is a case that broke a promise on the code after the first pass (one line on stderr and exit status 2
for a user mistake, nothing written outside --out, nothing good destroyed, no hang, no silent wrong
result), fixed at its root."""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
from pathlib import Path

import pytest

from fmu.errors import UserError
from rlfd.cli import main
from test_bad_input import _snapshot
from visualization.synthetic import write_synthetic_trajectory


@pytest.fixture(scope="module")
def traj_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_trajectory(tmp_path_factory.mktemp("traj") / "case1.csv", case=1, steps=40)


def _berth(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``berth argv`` in-process: (exit status, stderr)."""
    capsys.readouterr()
    try:
        status = main(argv)
    except SystemExit as exit_:
        status = exit_.code
    return status, capsys.readouterr().err


def _refused(argv: list[str], folder: Path, capsys: pytest.CaptureFixture[str], says: str = "") -> str:
    """``berth argv`` ends with exit 2, one line containing ``says``, no traceback, ``folder`` as it was."""
    before = _snapshot(folder)
    status, err = _berth(argv, capsys)
    lines = err.strip().splitlines()
    assert status == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    assert says.lower() in lines[0].lower(), lines[0]
    assert _snapshot(folder) == before, "the folder changed"
    return lines[0]


def _copy_trajectory(traj_file: Path, folder: Path, name: str = "t") -> Path:
    target = folder / f"{name}.csv"
    shutil.copy(traj_file, target)
    shutil.copy(traj_file.with_suffix(".json"), target.with_suffix(".json"))
    return target


def _rewrite_column(path: Path, column: str, change) -> None:
    """Replace ``column`` of the trajectory CSV ``path`` with ``change(values)``."""
    rows = list(csv.reader(path.read_text().splitlines()))
    i = rows[0].index(column)
    values = change([float(r[i]) for r in rows[1:]])
    for row, value in zip(rows[1:], values):
        row[i] = repr(float(value))
    path.write_text("\n".join(",".join(r) for r in rows) + "\n")


def _rewrite_sidecar(path: Path, **changes: object) -> None:
    sidecar = path.with_suffix(".json")
    data = json.loads(sidecar.read_text())
    data.update(changes)
    sidecar.write_text(json.dumps(data))


# ---- berth view --serve: the address must be one a browser can reach -------------------------------

@pytest.mark.parametrize("host", ["224.0.0.1", "255.255.255.255"])
def test_serve_refuses_a_multicast_or_broadcast_address(host: str) -> None:
    """Linux lets a TCP server bind to a multicast or broadcast address; nothing can connect to it, so
    `berth view --serve --host 224.0.0.1` printed a URL and served no one, forever."""
    from visualization.playback import check_listen_address

    with pytest.raises(UserError, match="not an address a browser can reach"):
        check_listen_address(host, 7000)


@pytest.mark.parametrize("host", ["127.0.0.1", "::1", "localhost", "0.0.0.0"])
def test_serve_still_takes_the_addresses_of_this_machine(host: str) -> None:
    from visualization.playback import check_listen_address

    check_listen_address(host, 7000)


# ---- berth view: what the plots refuse, the viewer and the video refuse too ------------------------

@pytest.mark.parametrize("column, value, says", [
    ("X", 1e300, "column X at row 3"),  # the page's float32 meshes held inf (a numpy warning, exit 0)
    ("time", 1e300, "column time at row 3"),  # the animation's clock at 1e300 s
    ("psi", -1e13, "column psi at row 3"),
])
@pytest.mark.parametrize("mode", ["--html", "--video"])
def test_view_refuses_a_number_beyond_the_plotting_limit(column: str, value: float, says: str, mode: str, traj_file: Path,
                                                         tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    traj = _copy_trajectory(traj_file, tmp_path)
    _rewrite_column(traj, column, lambda v: v[:2] + [value] + v[3:])
    out = "v.html" if mode == "--html" else "v.gif"
    _refused(["view", str(traj), mode, str(tmp_path / out)], tmp_path, capsys, says)


@pytest.mark.parametrize("command", [["view", "--video", "v.gif"], ["view", "--html", "v.html"], ["plot", "--out", "o"]])
def test_a_time_that_goes_back_is_one_line(command: list[str], traj_file: Path, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """A video of a trajectory whose time decreases had no frames: IndexError, a traceback."""
    monkeypatch.chdir(tmp_path)
    traj = _copy_trajectory(traj_file, tmp_path)
    _rewrite_column(traj, "time", lambda v: v[::-1])
    _refused([command[0], str(traj), *command[1:]], tmp_path, capsys, "column time at row 2")


def test_a_video_of_too_many_frames_is_refused_at_once(traj_file: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """A trajectory whose last time is 1e9 s asked for a billion frames: it drew until killed."""
    traj = _copy_trajectory(traj_file, tmp_path)
    _rewrite_column(traj, "time", lambda v: v[:-1] + [1e9])
    _refused(["view", str(traj), "--video", str(tmp_path / "v.gif")], tmp_path, capsys,
             "--speed: the video would have 1,000,000,001 frames")


@pytest.mark.parametrize("water", [[[0, 0], [10000, 0], [10000, 6], [0, 6]],  # 0 px high: ValueError, a traceback
                                   [[0, 0], [10, 0], [10, 3000], [0, 3000]]])  # 288,000 px high: minutes per frame
def test_a_video_of_a_long_thin_harbour_has_a_bounded_frame(water: list, traj_file: Path, tmp_path: Path) -> None:
    from PIL import Image

    from visualization.video import HEIGHT_PX, write_video

    traj = _copy_trajectory(traj_file, tmp_path)
    sidecar = json.loads(traj.with_suffix(".json").read_text())
    _rewrite_sidecar(traj, harbor={**sidecar["harbor"], "water": water})
    rows = traj.read_text().splitlines()[:4]
    traj.write_text("\n".join(rows) + "\n")
    out = write_video([traj], tmp_path / "v.gif")
    with Image.open(out) as image:
        assert image.width == 960 and HEIGHT_PX[0] <= image.height <= HEIGHT_PX[1]


# ---- berth sweep: a label, a file or an override that cannot be read is one line -------------------

TINY_SWEEP = ('title = "t"\nalgos = ["td3"]\ncases = [1]\nseeds = [0]\nepisodes = 2\nbackend = "twin"\n'
              '[settings]\nwarmup_steps = 50\nbatch_size = 16\ncheckpoint_every = 1\neval_every = 2\n')


@pytest.mark.parametrize("label, says", [("{learner!x}", "Unknown conversion"), ("{learner:d}", "Unknown format code"),
                                         ("{learner:%}", "Unknown format code")])
def test_a_label_that_cannot_be_filled_in_is_one_line(label: str, says: str, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text(TINY_SWEEP + f"[variants.a]\nlabel = {json.dumps(label)}\n")
    line = _refused(["sweep", str(sweep), "--status", str(tmp_path)], tmp_path, capsys, "s.toml: variants.a.label: cannot be filled in")
    assert says in line


@pytest.mark.parametrize("text", ["x = " + "[" * 100_000 + "]" * 100_000, "x = " + "{a=" * 5000 + "1" + "}" * 5000])
def test_a_sweep_file_nested_too_deeply_is_one_line(text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """tomllib parses recursively: RecursionError, a traceback of 3,000 lines."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(text)
    _refused(["sweep", str(sweep), "--status", str(tmp_path)], tmp_path, capsys, "s.toml: not a valid TOML file (nested too deeply)")


def test_an_override_nested_too_deeply_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = tmp_path / "s.toml"
    sweep.write_text(TINY_SWEEP)
    _refused(["sweep", str(sweep), "--status", str(tmp_path), "--set", "seeds=" + "[" * 100_000 + "]" * 100_000],
             tmp_path, capsys, "--set: seeds: the value is nested too deeply")


# ---- berth fmu build: whatever a compiler says is one line ------------------------------------------

def test_a_compiler_that_says_bytes_that_are_not_utf8_is_one_line(tmp_path_factory: pytest.TempPathFactory, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch,
                                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """A compiler in a Latin-1 locale (or one that prints binary): UnicodeDecodeError, a traceback."""
    script = tmp_path_factory.mktemp("cc") / "latin1-cc"
    script.write_text("#!/bin/sh\nprintf 'x.c:1: error: caract\\350re inconnu \\377\\n' >&2\nexit 1\n")
    script.chmod(0o755)
    monkeypatch.setenv("CC", str(script))
    monkeypatch.setenv("USV_BERTHING_CACHE", str(tmp_path_factory.mktemp("cache")))
    monkeypatch.chdir(tmp_path)
    line = _refused(["fmu", "build", "--out", "d", "--no-cache"], tmp_path, capsys, "failed on Vessel")
    assert "error: caract\ufffdre inconnu" in line


# ---- berth sweep --report: numbers the page cannot compute with, and outputs over inputs --------------

def _report_folder(folder: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    """A finished one-run sweep (tests/test_hardening_export_sweep.py's) with a good page written once."""
    from test_hardening_export_sweep import _good_page, report_folder

    _, run = report_folder(folder)
    _good_page(folder, capsys)
    return run


@pytest.mark.parametrize("file, row", [
    ("metrics.csv", "3,450,inf,0,1.0,1.0,3.0"),  # matplotlib: Axis limits cannot be NaN or Inf (a traceback)
    ("metrics.csv", "3,450,-inf,0,1.0,1.0,3.0"),
    ("evaluations.csv", "nan,300,-200,1,0.1,1.0,2.0"),  # int(nan) in the time-to-a-controller table (a traceback)
    ("evaluations.csv", "4,300,-200,1,0.1,1.0,inf"),
])
def test_a_run_file_with_a_number_that_is_not_finite_is_one_line(file: str, row: str, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from test_hardening_export_sweep import report_argv

    run = _report_folder(tmp_path, capsys)
    with (run / file).open("a") as handle:
        handle.write(row + "\n")
    _refused(report_argv(tmp_path), tmp_path, capsys, f"{run / file}: line")


# ---- an output never replaces one of the command's own inputs -----------------------------------------

@pytest.mark.parametrize("target, says", [("t.csv", "t.csv: the viewer page's name must end in .html"),
                                          ("t.json", "t.json: the viewer page's name must end in .html"),
                                          ("link.html", "link.html: would replace")])
def test_view_html_does_not_write_over_its_trajectory(target: str, says: str, traj_file: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """`berth view t.csv --html t.csv` replaced the trajectory with the page (now an --html must end in
    .html: a page of that name that is the trajectory itself, by a hard link, is still refused)."""
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    os.link(tmp_path / "t.csv", tmp_path / "link.html")
    _refused(["view", "t.csv", "--html", target], tmp_path, capsys, says)


def test_view_html_may_replace_a_symbolic_link(traj_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    """The rename replaces the link, not the file it names: nothing read is lost."""
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    (tmp_path / "page.html").symlink_to("t.csv")
    status, err = _berth(["view", "t.csv", "--html", "page.html"], capsys)
    assert status == 0, err
    assert not (tmp_path / "page.html").is_symlink() and (tmp_path / "t.csv").read_bytes() == traj_file.read_bytes()


@pytest.mark.parametrize("target", ["s.toml", "notes.md", "runs/r/config.json", "runs/r/metrics.csv"])
def test_a_report_does_not_write_its_page_over_a_file_it_reads(target: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """`--out s.toml` replaced the sweep file, `--out runs/r/config.json` a run's configuration, and
    `--notes notes.md --out notes.md` the notes, each with the page."""
    from test_hardening_export_sweep import report_folder

    monkeypatch.chdir(tmp_path)
    report_folder(tmp_path)
    (tmp_path / "notes.md").write_text("hand-written findings\n")
    argv = ["sweep", "s.toml", "--report", "runs", "--out", target, "--notes", "notes.md"]
    _refused(argv, tmp_path, capsys, f"--out: {target}: would replace")


def test_export_system_does_not_write_over_its_system_or_another_components_fmu(
        vessel_fmu_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Exporting SystemStructure.ssd into its own folder replaced it with the plain system; a component
    named after another's FMU file replaced that FMU."""
    monkeypatch.chdir(tmp_path)
    ssd = (Path(__file__).parent.parent / "examples" / "systems" / "vessel_harbor.ssd").read_text()
    shutil.copy(vessel_fmu_path, tmp_path / "boat.fmu")
    (tmp_path / "SystemStructure.ssd").write_text(ssd.replace('source="usv-berthing:vessel"', 'source="boat.fmu"'))
    _refused(["export-system", "SystemStructure.ssd", "--out", "."], tmp_path, capsys, "--out: SystemStructure.ssd: would replace")
    renamed = ssd.replace('source="usv-berthing:vessel"', 'source="vessel.fmu"').replace('"vessel"', '"boat"')
    (tmp_path / "SystemStructure.ssd").unlink()
    shutil.copy(vessel_fmu_path, tmp_path / "vessel.fmu")
    (tmp_path / "s.ssd").write_text(renamed.replace("<ssd:Elements>", '<ssd:Elements><ssd:Component name="vessel" '
                                                    'source="boat.fmu" type="application/x-fmu-sharedlibrary"/>'))
    _refused(["export-system", "s.ssd", "--out", "."], tmp_path, capsys, "would replace")


def test_export_system_into_the_folder_of_its_fmu_still_works(vessel_fmu_path: Path, tmp_path: Path,
                                                              monkeypatch: pytest.MonkeyPatch,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    ssd = (Path(__file__).parent.parent / "examples" / "systems" / "vessel_harbor.ssd").read_text()
    shutil.copy(vessel_fmu_path, tmp_path / "vessel.fmu")
    (tmp_path / "s.ssd").write_text(ssd.replace('source="usv-berthing:vessel"', 'source="vessel.fmu"'))
    status, err = _berth(["export-system", "s.ssd", "--out", ".", "--format", "ssp"], capsys)
    assert status == 0, err
    assert (tmp_path / "vessel.fmu").read_bytes() == vessel_fmu_path.read_bytes()


# ---- berth sweep --status only reads ----------------------------------------------------------------

def test_status_writes_nothing_into_the_run_directories(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Asking whether a run is running took its lock: the .lock of every run was rewritten with the
    asking process's pid (and on a folder that cannot be written every run read as running)."""
    from fmu.files import DirectoryLock
    from test_hardening_export_sweep import report_folder

    sweep, run = report_folder(tmp_path)
    (run / DirectoryLock.NAME).write_text("12345\n")
    before = _snapshot(tmp_path)
    status, err = _berth(["sweep", str(sweep), "--status", str(tmp_path / "runs")], capsys)
    assert status == 0, err
    assert _snapshot(tmp_path) == before
    with DirectoryLock(run):
        assert DirectoryLock(run).held()
        _berth(["sweep", str(sweep), "--status", str(tmp_path / "runs")], capsys)
    assert not DirectoryLock(run).held()


# ---- an .ssd's Integer parameter is checked when the file is read ----------------------------------

@pytest.mark.parametrize("value", ["99999999999999999999", "2147483648", "-2147483649"])
def test_an_integer_parameter_beyond_32_bits_in_an_ssd_is_one_line(value: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """export-system wrote 99999999999999999999 into SystemStructure.ssd and OspSystemStructure.xml for
    other tools (exit 0); berth refuses it where the FMU is set, other tools wrap it."""
    monkeypatch.chdir(tmp_path)
    ssd = (Path(__file__).parent.parent / "examples" / "systems" / "vessel_harbor.ssd").read_text()
    assert '<ssv:Integer value="0"/>' in ssd
    (tmp_path / "s.ssd").write_text(ssd.replace('<ssv:Integer value="0"/>', f'<ssv:Integer value="{value}"/>'))
    _refused(["export-system", "s.ssd", "--out", "o"], tmp_path, capsys, f"parameter 'integrator' is Integer (32 bits): {int(value)}")


@pytest.mark.parametrize("argv, target", [
    (["simulate", "--case", "1", "--actions", "a.csv", "--out", "a.csv", "--steps", "2"], "a.csv"),
    (["simulate", "--case", "1", "--harbor", "o.json", "--out", "o.csv", "--steps", "2"], "o.json"),  # the sidecar
    (["simulate", "--case", "1", "--disturbance", "d.json", "--out", "d.csv", "--steps", "2"], "d.json"),
])
def test_simulate_does_not_write_its_trajectory_over_an_input(argv: list[str], target: str, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    """`--actions a.csv --out a.csv` replaced the actions with the trajectory; a harbour or disturbance
    file named like the sidecar (o.json beside o.csv) with the sidecar."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a.csv").write_text("tau_u,tau_r\n0.1,0.1\n")
    shutil.copy(Path(__file__).parent.parent / "examples" / "harbors" / "paper.json", tmp_path / "o.json")
    (tmp_path / "d.json").write_text('{"current": {"speed": 0.02, "direction_deg": 30}}')
    _refused(argv, tmp_path, capsys, f"--out: {target}: would replace")


# ---- a harbour's approach region (version 3) must be one that poses can be drawn from -----------------

@pytest.mark.parametrize("polygon", [[[1, 1], [9, 5], [9, 5.000001]],  # a sliver: eval --starts 3 drew for ever
                                     [[1, 1], [5, 3], [9, 5]]])  # no area at all
def test_an_approach_region_too_thin_to_draw_from_is_one_line(polygon: list, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    harbour = json.loads((Path(__file__).parent.parent / "examples" / "harbors" / "paper.json").read_text())
    harbour["approach"]["polygon"] = polygon
    (tmp_path / "h.json").write_text(json.dumps(harbour))
    _refused(["simulate", "--start", "5,3,180", "--harbor", "h.json", "--out", "o.csv", "--steps", "2"], tmp_path, capsys,
             "approach.polygon")


# ---- berth eval --starts FILE --map ------------------------------------------------------------------


def test_a_pose_file_with_a_field_beyond_csvs_limit_is_one_line(tiny_run: Path, tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """csv.Error (field larger than field limit) escaped read_poses: a traceback."""
    poses = tmp_path / "p.csv"
    poses.write_text("X,Y,psi_deg\n" + "5" * 200_000 + ",3,0\n")
    _refused(["eval", str(tiny_run), "--starts", str(poses), "--quiet"], tmp_path, capsys, "p.csv: not a CSV file of poses")


def test_the_success_map_is_not_written_over_its_pose_file(tiny_run: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    poses = tmp_path / "p.png"
    poses.write_text("X,Y,psi_deg\n5,3,180\n")
    _refused(["eval", str(tiny_run), "--starts", str(poses), "--map", str(poses), "--quiet"], tmp_path, capsys,
             "--map: ")


# ---- the Python API: a saved model is written whole, a damaged .zip is one error ----------------------

def _no_space(*args: object, **kwargs: object) -> None:
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


@pytest.mark.parametrize("target", ["good", "new/run", "new.zip"])
def test_a_full_disk_while_saving_a_model_keeps_the_old_save_and_leaves_nothing_new(
        target: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Model.save of a run directory wrote config.json, then failed on checkpoints/last.pt: the old
    save held the new config beside the old checkpoint, and a new folder was left half written."""
    import torch

    from rlfd.api import TD3
    from rlfd.envs import BerthingEnv

    model = TD3(BerthingEnv(case=1, backend="twin"), warmup_steps=50, batch_size=16).learn(1)
    model.save(tmp_path / "good")
    model.learn(1)
    before = _snapshot(tmp_path)
    monkeypatch.setattr(torch, "save", _no_space)
    with pytest.raises(UserError, match="cannot write the model"):
        model.save(tmp_path / target)
    assert _snapshot(tmp_path) == before


def test_a_zip_with_a_damaged_deflate_stream_is_one_error(tmp_path: Path) -> None:
    """zlib.error (invalid literal/lengths set) escaped Model.load."""
    import zipfile

    from rlfd.api import Model, TD3
    from rlfd.envs import BerthingEnv

    TD3(BerthingEnv(case=1, backend="twin"), warmup_steps=50, batch_size=16).save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as archive:
        info = archive.getinfo("checkpoints/last.pt")
    data = bytearray((tmp_path / "m.zip").read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for k in range(start + 10, start + 60):
        data[k] ^= 0xFF
    (tmp_path / "bad.zip").write_bytes(bytes(data))
    with pytest.raises(UserError, match="bad.zip: not a zip file of a saved model"):
        Model.load(tmp_path / "bad.zip")


@pytest.mark.parametrize("settings", [dict(disturbance="windy"), dict(disturbance=[[0, 1], 2]),
                                      dict(start_state="here"), dict(start_state=[None] * 6)])
def test_gym_vector_settings_that_are_not_numbers_are_a_user_error(settings: dict) -> None:
    """np.asarray("windy", dtype=float): ValueError, not the settings' one-line error."""
    import gymnasium

    import rlfd  # noqa: F401 (registers USVBerthing-v0)

    name = next(iter(settings))
    with pytest.raises(UserError, match=f"{name} must be"):
        gymnasium.make("USVBerthing-v0", backend="twin", **settings).reset(seed=0)


# ---- berth robustness --cases 0 ------------------------------------------------------------------------

def test_robustness_from_case_0_is_one_line(tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Case 0 (a pose cell's mark) tested the run's own case and recorded case 0 in cells.csv, exit 0."""
    argv = ["robustness", str(tiny_run), "--out", str(tmp_path / "rob"), "--cases", "0", "--speeds", "0",
            "--directions", "1", "--quiet"]
    _refused(argv, tmp_path, capsys, "case")


def test_a_pose_grid_beyond_max_cells_is_refused_before_the_poses_are_drawn(tiny_run: Path, tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch,
                                                                           capsys: pytest.CaptureFixture[str]) -> None:
    """--starts 100000 drew all 100,000 poses (about 2 minutes) before saying the grid was too big."""
    import fmu.harbor.approach

    def no_drawing(*args: object, **kwargs: object) -> None:
        raise AssertionError("poses drawn before the grid was checked")

    monkeypatch.setattr(fmu.harbor.approach, "draw_pose", no_drawing)
    argv = ["robustness", str(tiny_run), "--out", str(tmp_path / "rob"), "--starts", "100000", "--quiet"]
    _refused(argv, tmp_path, capsys, "--max-cells: 3,200,000 cells")


# ---- berth train --resume with another learner ---------------------------------------------------------

def test_resuming_a_run_as_another_learner_is_one_line(tiny_run: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """--algo sgac --resume on a td3 run: KeyError 'sequences' (a setting td3 has not), a traceback."""
    run = Path(shutil.copytree(tiny_run, tmp_path / "run"))
    argv = ["train", "--algo", "sgac", "--case", "1", "--episodes", "3", "--seed", "0", "--backend", "twin", "--quiet",
            "--out", str(run), "--resume"]
    line = _refused(argv, tmp_path, capsys, "config.json differs in algo")
    assert "--resume" in line


# ---- an empty argument is never the current folder --------------------------------------------------------

@pytest.mark.parametrize("argv, says", [
    (["plot", "t.csv", "--out", ""], "--out: is empty"),  # wrote the figures into the current folder
    (["view", "t.csv", "--html", ""], "--html: is empty"),
    (["view", "", "--html", "v.html"], "TRAJ.csv|RUN_DIR: is empty"),
    (["simulate", "--case", "1", "--harbor", "", "--out", "o.csv"], "--harbor: is empty"),
    (["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin", "--quiet",
      "--out", ""], "--out: is empty"),  # trained into the current folder ("$RUN" unset)
    (["train", "--algo", "td3", "--case", "1", "--episodes", "1", "--seed", "0", "--backend", "twin", "--quiet",
      "--out", "r", "--tensorboard", ""], "--tensorboard: is empty"),
    (["fmu", "build", "--out", ""], "--out: is empty"),
])
def test_an_empty_argument_is_one_line(argv: list[str], says: str, traj_file: Path, tmp_path: Path,
                                       monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    _copy_trajectory(traj_file, tmp_path)
    _refused(argv, tmp_path, capsys, says)
