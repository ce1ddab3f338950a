"""The sixth hostile pass (issue 31, docs/reliability.md; the harness is experiments/hostile_pass_6.py): the
build caches, the compiler's temporaries, Ctrl-C through torch, and the advice a failed run gives. Each
test is a case that broke a promise on the code after the fifth pass, fixed at its root."""

from __future__ import annotations

import _thread
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from fmu.errors import UserError
from fmu.fmi import build, compiler
from test_hardening_second import _berth

ROOT = Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "examples" / "pretrained" / "sgac-case1"
LOAD_ROLLOUT = "from rlfd.mpbe.mpbe_kernel import library; library().mpbe_rollout; print('loaded')"


def _python(code: str, env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """``code`` in a fresh interpreter (a SIGBUS there does not end the tests)."""
    return subprocess.run([sys.executable, "-c", code], env={**os.environ, **env}, cwd=cwd, capture_output=True,
                          text=True, timeout=300)


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A cache holding MPBE's rollout, built once for the tests below (each damages a copy)."""
    cache = tmp_path_factory.mktemp("kernel-cache")
    done = _python(LOAD_ROLLOUT, {build.CACHE_ENV: str(cache)}, cache)
    assert done.returncode == 0, done.stderr
    return cache


def _rollouts(cache: Path) -> list[Path]:
    return sorted((cache / "kernels").glob("mpbe_rollout-*.so"))


# ---- 1. a damaged cached kernel is built again, never loaded ------------------------------------------

@pytest.mark.parametrize("damage", ["truncated", "empty", "header-only", "garbage", "not-elf", "a-folder"])
def test_a_damaged_cached_kernel_is_built_again(damage: str, built_cache: Path, tmp_path: Path) -> None:
    """Before: SIGBUS (a truncated library mapped by dlopen) or an OSError traceback from ctypes."""
    cache = tmp_path / "cache"
    shutil.copytree(built_cache, cache)
    [library] = _rollouts(cache)
    data = library.read_bytes()
    if damage == "a-folder":
        library.unlink()
        library.mkdir()
    else:
        library.write_bytes({"truncated": data[:len(data) // 3], "empty": b"", "header-only": data[:64],
                             "garbage": b"\x7fELF" + b"\0" * 500, "not-elf": b"hello\n" * 100}[damage])
    done = _python(LOAD_ROLLOUT, {build.CACHE_ENV: str(cache), "TMPDIR": str(tmp_path)}, tmp_path)
    assert done.returncode == 0 and done.stdout.strip() == "loaded", (done.returncode, done.stderr[-600:])
    if damage != "a-folder":  # rebuilt in place, whole; a folder in the way is left alone
        assert library.read_bytes() == data
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]  # nothing left in $TMPDIR


def test_an_intact_entry_is_loaded_without_compiling(built_cache: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    import rlfd.mpbe.mpbe_kernel as kernel

    cache = tmp_path / "cache"
    shutil.copytree(built_cache, cache)
    monkeypatch.setenv(build.CACHE_ENV, str(cache))
    monkeypatch.setattr(kernel, "_LIBRARY", None)
    monkeypatch.setattr(build, "compile_library", lambda *a, **k: pytest.fail("compiled an intact entry"))
    assert kernel.library().mpbe_rollout


@pytest.mark.parametrize("where", ["a-file", "in-proc", "kernels-a-file"])
def test_a_cache_that_cannot_be_made_builds_in_a_temporary_folder(where: str, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: a NotADirectoryError or FileNotFoundError traceback (``berth train --algo sgac``)."""
    import rlfd.mpbe.mpbe_kernel as kernel

    (tmp_path / "file").write_text("not a folder")
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "kernels").write_text("not a folder")
    root = {"a-file": tmp_path / "file", "in-proc": Path("/proc/self/usv"), "kernels-a-file": tmp_path / "cache"}[where]
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv(build.CACHE_ENV, str(root))
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.setattr(kernel, "_LIBRARY", None)
    assert kernel.library().mpbe_rollout
    assert list(scratch.iterdir()) == []  # the temporary build is gone once loaded
    assert (tmp_path / "file").read_text() == "not a folder"


def test_an_unusable_cache_still_builds_the_fmu(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: ``DIR/vessel.fmu: cannot write the FMU: Not a directory``, naming the output, not the cache."""
    from fmu.fmi.models import build_vessel_fmu

    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path / "file"))
    assert build_vessel_fmu(tmp_path / "out").is_file()


# ---- 2. a stopped compile leaves none of the compiler's temporaries ----------------------------------------

SLOW_CC = """#!/bin/sh
: > "${TMPDIR:-/tmp}/ccLEFT.s"
sleep 30
"""


@pytest.fixture
def slow_compiler(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A compiler that writes a temporary into $TMPDIR, as gcc does, then takes its time; $TMPDIR is tmp_path/tmp."""
    script = tmp_path / "slow-cc"
    script.write_text(SLOW_CC)
    script.chmod(0o755)
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads $TMPDIR again
    (tmp_path / "k.c").write_text("int k(void) { return 1; }\n")
    return script


def test_a_compile_past_its_time_leaves_no_temporary(slow_compiler: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: the compiler's process group was killed (SIGKILL) and its ccLEFT.s stayed in $TMPDIR."""
    monkeypatch.setenv(compiler.COMPILE_TIMEOUT_ENV, "1")
    with pytest.raises(UserError, match="did not finish k within 1 s"):
        build.compile_library(str(slow_compiler), tmp_path, ["k.c"], tmp_path / "k.so", "k")
    assert list((tmp_path / "tmp").iterdir()) == []


def test_ctrl_c_during_a_compile_leaves_no_temporary(slow_compiler: Path, tmp_path: Path) -> None:
    """Before: Ctrl-C during ``berth fmu build`` left gcc's ccXXXXXX.s (and .o) files in $TMPDIR."""
    timer = threading.Timer(1.0, _thread.interrupt_main)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            build.compile_library(str(slow_compiler), tmp_path, ["k.c"], tmp_path / "k.so", "k")
    finally:
        timer.cancel()
    assert list((tmp_path / "tmp").iterdir()) == []


def test_ctrl_c_while_a_build_removes_its_scratch_folder_leaves_none(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: Ctrl-C while tempfile.TemporaryDirectory removed a build's scratch folder (fmu-Vessel-XXXX, the
    sixth pass's sigint-fmu-build-fmi3-1.8s) stopped the removal and left the folder half removed in $TMPDIR."""
    from fmu.fmi.models import build_vessel_fmu

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    real = shutil.rmtree
    interrupted = []

    def interrupted_once(path: object, *args: object, **kwargs: object) -> None:
        if "fmu-Vessel-" in str(path) and not interrupted:
            interrupted.append(path)
            raise KeyboardInterrupt  # Ctrl-C as the removal starts
        real(path, *args, **kwargs)

    monkeypatch.setattr(shutil, "rmtree", interrupted_once)
    with pytest.raises(KeyboardInterrupt):
        build_vessel_fmu(tmp_path / "out", use_cache=False)
    assert interrupted and list(scratch.iterdir()) == []


# ---- 3. Ctrl-C that a library turns into another exception is still Ctrl-C ----------------------------------

def test_an_interrupt_torch_turns_into_its_export_error_is_one_interrupted_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: a traceback ending in TorchExportError (AttributeError: module 'torch._dynamo' has no attribute
    'exc'): torch's exporter evaluates ``except torch._dynamo.exc.UserError`` while the interrupt stops that import."""
    import torch

    def interrupted_import(*args: object, **kwargs: object) -> None:
        try:
            raise KeyboardInterrupt  # Ctrl-C in the middle of ``import torch._dynamo``
        except BaseException:
            try:
                raise AttributeError("module 'torch._dynamo' has no attribute 'exc'")
            except AttributeError as exc:
                raise RuntimeError("Failed to export the model with torch.export.") from exc

    monkeypatch.setattr(torch.onnx, "export", interrupted_import)
    monkeypatch.chdir(tmp_path)
    status, err = _berth(["export", str(PRETRAINED), "--out", "o.onnx"], capsys)
    assert (status, err) == (130, "berth export: interrupted\n")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("module", ["gymnasium", "numpy", "rlfd.config"])
def test_ctrl_c_while_berth_imports_is_one_line(module: str, tmp_path: Path) -> None:
    """Before: a traceback ending in KeyboardInterrupt, or numpy's ImportError ('PyCapsule_Import could not import
    module "datetime"'), when Ctrl-C came in the half second berth takes to start (the imports of import rlfd,
    then of rlfd.cli). Now Ctrl-C is held until they are done, then one line."""
    code = ("import os, runpy, signal, sys\n"
            "class Interrupt:  # Ctrl-C as MODULE starts to import\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            f"        if name == {module!r}:\n"
            "            os.kill(os.getpid(), signal.SIGINT)\n"
            "sys.meta_path.insert(0, Interrupt())\n"
            "sys.argv = ['berth', 'simulate', '--help']\n"
            "runpy.run_module('rlfd.cli', run_name='__main__', alter_sys=True)\n")
    done = _python(code, {}, tmp_path)
    assert done.stderr == f"{'berth' if module == 'rlfd.config' else 'import rlfd'}: interrupted\n", done.stderr[-600:]
    assert done.returncode == -2  # the interpreter ends as Ctrl-C does (a shell shows 130)


def test_ctrl_c_while_the_parser_is_built_is_one_line(monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    """Before: KeyboardInterrupt out of rlfd.cli.main (its commands' modules are imported before its handlers)."""
    import rlfd.cli

    def interrupted() -> None:
        raise KeyboardInterrupt  # as a command's module is imported

    monkeypatch.setattr(rlfd.cli, "build_parser", interrupted)
    try:
        assert _berth(["simulate", "--help"], capsys) == (130, "berth: interrupted\n")
    except KeyboardInterrupt:
        pytest.fail("KeyboardInterrupt came out of main")


def test_ctrl_c_in_the_finalizer_of_an_fmu_is_not_lost(vessel_fmu_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """Before: Ctrl-C while the garbage collector removed an FMU's extracted files (berth export-system at about
    1.2 s) was printed as "Exception ignored in: <finalize object ...>" with its traceback, the command went on
    to exit 0, and the folder stayed half removed in $TMPDIR. The same for any ``__del__``."""
    import gc

    import fmu.fmi.instance as instance
    import rlfd.commands.plot_cmd

    real = shutil.rmtree
    calls, folders = [], []

    def interrupted_once(path: str, *args: object, **kwargs: object) -> None:
        calls.append(path)
        if len(calls) == 1:
            raise KeyboardInterrupt  # Ctrl-C in the middle of the removal
        real(path, *args, **kwargs)

    def command(args: object) -> int:
        loaded = instance.FMU(vessel_fmu_path)
        folders.append(loaded.unzip_dir)
        del loaded  # its finalizer runs here, and Ctrl-C comes in it
        gc.collect()
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:  # the command goes on until the interrupt comes again
            pass
        return 0

    monkeypatch.setattr(shutil, "rmtree", interrupted_once)
    monkeypatch.setattr(rlfd.commands.plot_cmd, "run", command)
    try:
        assert _berth(["plot", "t.csv", "--out", "p"], capsys) == (130, "berth plot: interrupted\n")
    except KeyboardInterrupt:
        pytest.fail("the interrupt came after main")
    assert not folders[0].exists()


def test_ctrl_c_during_the_import_of_torch_comes_when_it_is_imported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    """Before: Ctrl-C during ``import torch`` (the first seconds of berth train, eval, export) aborted the process
    with SIGABRT ('terminate called after throwing an instance of pybind11::error_already_set'), was swallowed
    (the command went on, exit 0) or came back as 'ImportError: cannot load module more than once per process'.
    berth now holds Ctrl-C while torch imports and raises it after: here a module that is Ctrl-C'd half way."""
    import rlfd.cli

    (tmp_path / "held_module.py").write_text("import os, signal, sys\n"
                                             "os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C half way\n"
                                             "sys.held_module_done = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(rlfd.cli, "HELD_IMPORTS", ("held_module",), raising=False)

    import rlfd.commands.plot_cmd

    def command(args: object) -> int:
        import held_module  # noqa: F401
        return 0

    monkeypatch.setattr(rlfd.commands.plot_cmd, "run", command)  # what berth plot runs
    try:
        assert _berth(["plot", "t.csv", "--out", str(tmp_path / "p")], capsys) == (130, "berth plot: interrupted\n")
    except KeyboardInterrupt:
        pytest.fail("Ctrl-C came in the middle of the import, not after it")
    assert getattr(sys, "held_module_done", False)  # the import ran to its end
    del sys.held_module_done
    sys.modules.pop("held_module", None)


def test_an_onnx_export_leaves_nothing_in_tmpdir(tmp_path: Path) -> None:
    """Before: torch's ``$TMPDIR/torchinductor_USER``, made on importing torch._dynamo, stayed after every export."""
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env = {**os.environ, "TMPDIR": str(scratch)}
    env.pop("TORCHINDUCTOR_CACHE_DIR", None)
    done = subprocess.run([sys.executable, "-m", "rlfd.cli", "export", str(PRETRAINED), "--out", "o.onnx"], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "o.onnx").is_file() and list(scratch.iterdir()) == []


# ---- 4. a failed run's advice: "free the space" only for a full disk; one FMU file read once -----------------

@pytest.mark.parametrize("error", ["fmu", "disk"])
def test_a_failed_run_advises_freeing_space_only_for_a_full_disk(error: str, tmp_path: Path,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: "vessel at t=0 s: fmi2Instantiate returned fmi2Error: ...; the run is kept up to its last
    checkpoint: free the space and resume it"."""
    import errno

    import rlfd.runs.checkpoint
    from fmu.errors import FMUError
    from rlfd.config import make_config
    from rlfd.training.train import train

    real = rlfd.runs.checkpoint.save_checkpoint
    calls = []

    def fail_on_second(path: Path, payload: object) -> None:
        calls.append(path)
        if len(calls) == 2:
            if error == "disk":
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            raise FMUError("vessel", 0.0, "fmi2Instantiate returned fmi2Error")
        real(path, payload)

    monkeypatch.setattr(rlfd.runs.checkpoint, "save_checkpoint", fail_on_second)
    config = make_config(algo="td3", case=1, episodes=3, seed=0, backend="twin", warmup_steps=50, batch_size=16,
                         checkpoint_every=1, eval_every=3)
    with pytest.raises(UserError) as raised:
        train(config, tmp_path / "run", progress=False)
    text = str(raised.value)
    if error == "disk":
        assert text.endswith("the run is kept up to its last checkpoint: free the space and resume it"), text
    else:
        assert "free the space" not in text and text.endswith(
            "the run is kept up to its last checkpoint: resume it (berth train --resume, or run the sweep again)"), text


def test_an_fmu_replaced_while_it_is_read_is_read_as_one_build(vessel_fmu_path: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """Before: the model description was read from the file, then the file extracted again: another process
    handing another build out to the same path (``cache/fmu/vessel.fmu``, a sweep's workers after the sources
    changed) in between gave the GUID of one build and the binary of the other, "fmi2Instantiate: GUID {...}
    does not match {...}"."""
    import fmu.fmi.instance as instance
    from fmpy import read_model_description
    from fmu.fmi.models import build_vessel_fmu
    from fmu.fmi.runtime import FMUInstance

    monkeypatch.setenv(build.CACHE_ENV, str(tmp_path / "cache"))
    other = build_vessel_fmu(tmp_path / "other", starts={"m11": 1234.0})  # another build: another GUID
    guid = read_model_description(str(other)).guid
    shared = tmp_path / "vessel.fmu"
    shutil.copyfile(vessel_fmu_path, shared)
    real = instance.extract

    def replaced_first(filename: str, unzipdir: str) -> str:
        os.replace(other, shared)  # the other process's hand-out lands now
        return real(filename, unzipdir=unzipdir)

    monkeypatch.setattr(instance, "extract", replaced_first)
    loaded = instance.FMU(shared)
    assert loaded.model_description.guid == guid
    FMUInstance(loaded).free()  # instantiates: the binary's GUID is the description's
