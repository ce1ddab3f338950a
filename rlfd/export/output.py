"""Where an export writes (docs/reliability.md): the format of an output path and its atomic writer
(a temporary beside the output, renamed over it when the export succeeds, removed if not)."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from fmu.errors import UserError
from fmu.files import atomic_output, new_folder


FORMATS = {".fmu": "fmu", ".onnx": "onnx"}


def output_format(out_path: str | os.PathLike, fmt: str | None) -> str:
    suffix = Path(out_path).suffix.lower()
    if fmt is None:
        if suffix not in FORMATS:
            raise UserError(f"{out_path}: extension must be .fmu or .onnx (or give the format)", field="out")
        return FORMATS[suffix]
    if fmt not in FORMATS.values():
        raise UserError(f"{fmt}: must be fmu or onnx", field="format")
    if FORMATS.get(suffix) != fmt:
        raise UserError(f"{out_path}: extension does not match the format {fmt} (expected .{fmt})", field="out")
    return fmt


def _check_output(out_path: str | os.PathLike, fmt: str) -> None:
    output_format(out_path, fmt)
    if Path(out_path).is_dir():
        raise UserError(f"{out_path}: is a directory", field="out")


@contextmanager
def _atomic_output(out_path: str | os.PathLike, suffix: str) -> Iterator[Path]:
    """fmu.files.atomic_output with the export's errors: a temporary beside ``out_path`` (ending in
    ``suffix``, which the ONNX writer needs), renamed over it when the block succeeds, removed if not."""
    out_path = Path(out_path)
    if out_path.is_dir():
        raise UserError(f"{out_path}: is a directory", field="out")
    try:
        with new_folder(out_path.parent), atomic_output(out_path) as partial:  # no folder left by a failed export
            named = partial.with_name(partial.name + suffix)
            try:
                yield named
                os.replace(named, partial)
            finally:
                named.unlink(missing_ok=True)
    except OSError as exc:
        raise UserError(f"{out_path}: cannot write ({exc.strerror or exc})", field="out") from None
