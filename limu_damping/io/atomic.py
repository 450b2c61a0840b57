"""Outputs that appear only when complete: a temporary sibling renamed into place.

:func:`output_dir` builds a folder (a report, a set of plots) under a hidden sibling and moves it to
its path only when the ``with`` block succeeds; :func:`write_text` does the same for one file. A
failure or Ctrl-C leaves the previous content (or nothing) and no partial output. The checks
(:func:`check_output_file`, :func:`check_output_folder`) run before the work and raise
:class:`~limu_damping.io.bag.topics.OutputRefusedError` (exit code 2) with one line.
(Bags: :class:`~limu_damping.io.bag.writer.BagWriter`, same rule.)
"""
from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from limu_damping.io.bag.topics import OutputRefusedError
from limu_damping.params.exit_codes import WriteFailedError

__all__ = ['check_output_file', 'check_output_folder', 'output_dir', 'write_text']


def _check_parent(path: Path, what: str) -> None:
    parent = path.parent
    if not parent.is_dir():
        raise OutputRefusedError(f'parent directory {parent} of {what} {path} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputRefusedError(f'{what} {path}: directory {parent} is not writable')


def check_output_file(path, *, overwrite: bool = False, what: str = 'output') -> Path:
    """Refuse a file output before the work: it exists (unless ``overwrite``), is a folder, or its
    folder is missing or not writable."""
    path = Path(path)
    if path.is_dir():
        raise OutputRefusedError(f'{what} {path} is a directory')
    if path.exists() and not overwrite:
        raise OutputRefusedError(f'{what} {path} exists; not overwriting (use --overwrite)')
    _check_parent(path, what)
    return path


def check_output_folder(path, *, overwrite: bool = False, what: str = 'output folder',
                        pattern: str = '*') -> Path:
    """Refuse a folder output before the work: it is a file, its parent is missing or not
    writable, or (unless ``overwrite``) it exists with entries matching ``pattern``."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputRefusedError(f'{what} {path} exists and is not a directory')
    if path.is_dir() and not overwrite and any(path.glob(pattern)):
        raise OutputRefusedError(f'{what} {path} already holds {pattern} files; not overwriting '
                                 '(use --overwrite)')
    _check_parent(path, what)
    return path


@contextlib.contextmanager
def output_dir(path, *, merge: bool = False):
    """Yield a fresh temporary sibling of ``path`` to fill; on success it replaces ``path``
    (``merge``: its files are moved into an existing ``path`` instead, replacing same-named ones);
    on an exception it is removed and ``path`` is untouched."""
    path = Path(path)
    tmp_root = path.parent / f'.{path.name}.partial-{os.getpid()}'
    shutil.rmtree(tmp_root, ignore_errors=True)
    tmp = tmp_root / path.name
    try:
        tmp.mkdir(parents=True)
    except OSError as exc:
        raise WriteFailedError(f'cannot create {path}: {exc.strerror or exc}') from None
    try:
        yield tmp
        if merge and path.is_dir():
            for entry in tmp.iterdir():
                os.replace(entry, path / entry.name)
        else:
            if path.exists():
                old = tmp_root / (path.name + '.old')
                os.replace(path, old)
            os.replace(tmp, path)
    except OSError as exc:
        raise WriteFailedError(f'cannot write {path}: {exc.strerror or exc}') from None
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)


def write_text(path, text: str, encoding: str = 'utf-8') -> None:
    """Write ``text`` to a temporary sibling of ``path`` and rename it into place."""
    path = Path(path)
    tmp = path.parent / f'.{path.name}.partial-{os.getpid()}'
    try:
        tmp.write_text(text, encoding=encoding)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise WriteFailedError(f'cannot write {path}: {exc.strerror or exc}') from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
