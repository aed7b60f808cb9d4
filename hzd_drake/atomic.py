"""Atomic file output: everything the package writes goes to a temporary file beside its target
and is renamed into place only when complete, so a failure (or a crash) never leaves a
half-written URDF, gait or figure behind (DESIGN §6: "nothing half-written")."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike):
    """Yield a temporary path beside ``target`` (same suffix, so writers that pick a format by
    the name still work); on success it replaces ``target`` with the umask's permissions, on
    failure it is removed."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=target.suffix)
    os.close(fd)
    try:
        yield Path(temporary)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temporary, 0o666 & ~umask)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
        raise


def write_text(target: str | os.PathLike, text: str) -> Path:
    with atomic_path(target) as temporary:
        temporary.write_text(text)
    return Path(target)


def save_figure(figure, target: str | os.PathLike, **kwargs) -> Path:
    with atomic_path(target) as temporary:
        figure.savefig(temporary, **kwargs)
    return Path(target)
