"""Writing the viewer's and the plots' files: all of them or none, the folder made only for them.

docs/reliability.md: a refused or failed command leaves its output folder as it was. The callers
draw and check everything first and hand the finished bytes here.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Mapping
from pathlib import Path

from fmu.errors import UserError
from fmu.files import atomic_outputs, check_not_an_input, new_folder


def write_files(folder: str | os.PathLike, files: Mapping[str, bytes], what: str, field: str | None = None,
                inputs: Iterable[str | os.PathLike] = ()) -> list[Path]:
    """Write ``files`` (name -> bytes) into ``folder``, creating it if missing, as a group: every
    temporary is complete and synced before the first rename (``fmu.files.atomic_outputs``). On a failure
    (a full disk, Ctrl-C) the temporaries and the folders made here are removed (``fmu.files.new_folder``); an OSError
    becomes a UserError naming the file (``what``: "figure", "HTML file"). A file that would
    replace one of the command's ``inputs`` is refused first. Returns the paths."""
    folder = Path(folder)
    paths = [folder / name for name in files]
    inputs = list(inputs)
    for path in paths:
        check_not_an_input(path, inputs, field)
    current = folder
    try:
        with new_folder(folder), atomic_outputs() as stage:  # a folder made here goes again on a failure
            for path, data in zip(paths, files.values()):
                current = path
                stage(path).write_bytes(data)
    except OSError as exc:
        if current == folder:  # the folder itself could not be made
            raise UserError(f"{folder}: cannot create the folder ({exc.strerror})", field=field) from None
        raise UserError(f"{current}: cannot write the {what} ({exc.strerror})") from None
    return paths
