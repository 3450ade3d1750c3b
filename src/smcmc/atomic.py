"""Writing files safely: an atomic replacement, and a check before the work that an output can
be written at all.

Every file the package writes (scans, scenario archives, checkpoints, clutter maps, figures,
study results, benchmark tables) goes through :func:`atomic_write`, so that no reader ever sees
half a file; and every output a command names is checked with :func:`check_output_path` or
:func:`check_output_folder` before any work is done for it. The models, the data files and every
layer above them use these, so they depend on nothing of the package.
"""

from __future__ import annotations

import os
import tempfile
import uuid
from collections.abc import Callable
from pathlib import Path


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> None:
    """Write to a temporary file in the same folder, then rename: no reader sees half a file.

    An ``OSError`` (a folder that cannot be created or written, a full disk) names ``path``,
    not the temporary file.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _naming_target(exc, path) from None
    # A name unique to this writer, so that concurrent writers of one folder never collide;
    # the suffix is kept because some writers (np.savez) choose the format by it.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        write(tmp)
        tmp.replace(path)
    except OSError as exc:
        raise _naming_target(exc, path) from None
    finally:
        try:
            if tmp.exists():
                tmp.unlink()
        except OSError:
            pass


def _naming_target(exc: OSError, path: Path) -> OSError:
    """The same error (type and errno), its message naming ``path``."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    if exc.errno is None:
        return OSError(f"cannot write {path}: {reason}")
    return OSError(exc.errno, f"cannot write {path}: {reason}")


def check_output_path(path: str | Path, flag: str) -> Path:
    """Make sure a file can be written at ``path`` before any work is done for it.

    The nearest existing folder on the way to ``path`` must be a folder in which a file can be
    created (tried with a probe file, removed at once), and ``path`` must not be a folder.
    Raises ``ValueError`` starting with ``flag`` and naming ``path``.
    """
    path = Path(path)
    if path.name in ("", ".", "..") or path.is_dir():
        raise ValueError(f"{flag}: {str(path)!r} is a folder, not a file name")
    _check_folder(path.parent, flag, path)
    return path


def check_output_folder(path: str | Path, flag: str) -> Path:
    """Make sure files can be written in the folder ``path`` (which may not exist yet)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{flag}: {str(path)!r} exists and is not a folder")
    _check_folder(path, flag, path)
    return path


def _check_folder(folder: Path, flag: str, target: Path) -> None:
    probe = folder.absolute()
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{flag}: cannot write {str(target)!r}: {str(probe)!r} is not a folder")
    try:
        fd, name = tempfile.mkstemp(dir=probe, prefix=".smcmc-probe-")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise ValueError(
            f"{flag}: cannot write {str(target)!r}: {reason} (folder {str(probe)!r})"
        ) from None
