"""Numeric text tables (CSV or whitespace-separated), errors naming the file, line and column.

:func:`read_table` reads a whole table through numpy's C parser (``numpy.loadtxt``: a million lines
in about a second) and, only when that fails or a value is not finite, scans the file in Python to
name the first offending line and column in one line (:class:`TableError`). Times are read exactly:
a decimal time column is converted to integer nanoseconds from its text, digit by digit, so that
``1700000000.123456789`` keeps its last nanosecond (float64 seconds would lose it).

Layout understood: optional ``# key: value`` lines (metadata, before the header), other ``#`` lines
(comments, anywhere), blank lines (skipped), an optional header row of column names, then one row
of numbers per line, separated by commas or by whitespace (detected from the first data line).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

__all__ = ['TableError', 'Table', 'read_table', 'TIME_UNITS_NS', 'time_to_ns', 'format_float']

#: Time units of a time column and their length in nanoseconds.
TIME_UNITS_NS = {'s': 1_000_000_000, 'ms': 1_000_000, 'us': 1_000, 'ns': 1}
_META = re.compile(r'^#\s*([A-Za-z_][A-Za-z0-9_]*)\s*[:=]\s*(.*?)\s*$')


class TableError(ValueError):
    """A text table cannot be read; the message names the file, line and column in one line."""


@dataclass
class Table:
    """A numeric table: columns by name (the header's, or ``c1``, ``c2``, ... without one)."""

    path: Path
    names: list[str]
    data: np.ndarray                       # (n, k) float64
    meta: dict[str, str] = field(default_factory=dict)
    header_line: int = 0                   # 1-based line of the header (0: none)
    first_data_line: int = 1
    _line_of_row: np.ndarray | None = None

    def __len__(self) -> int:
        return self.data.shape[0]

    def column(self, name: str) -> np.ndarray:
        return self.data[:, self.names.index(name)]

    def line(self, row: int) -> int:
        """1-based file line of data row ``row`` (scans the file once, on first use)."""
        if self._line_of_row is None:
            lines = []
            with open(self.path, encoding='utf-8', errors='replace') as f:
                for no, text in enumerate(f, 1):
                    if no < self.first_data_line:
                        continue
                    s = text.strip()
                    if s and not s.startswith('#'):
                        lines.append(no)
            self._line_of_row = np.array(lines, np.int64)
        return int(self._line_of_row[row])

    def error(self, row: int, column: str, problem: str) -> TableError:
        """A :class:`TableError` for data row ``row``, column ``column``."""
        return TableError(f'{self.path}:{self.line(row)}: column {column}: {problem}')


def format_float(x: float) -> str:
    """Shortest text that reads back as the same float64 (``repr``)."""
    return repr(float(x))


def time_to_ns(text: np.ndarray, unit: str) -> np.ndarray:
    """Integer nanoseconds from decimal time strings (bytes or str array) in ``unit``, exactly when
    the text has at most the unit's sub-nanosecond digits (rounded to the nearest ns otherwise);
    exponent notation goes through float64. Raises ValueError naming the first bad entry index."""
    scale = TIME_UNITS_NS[unit]
    digits = len(str(scale)) - 1
    s = np.char.strip(np.asarray(text).astype('U'))
    out = np.empty(s.shape, np.int64)
    simple = np.char.isdigit(np.char.replace(np.char.lstrip(s, '-+'), '.', '')) & (
        np.char.count(s, '.') <= 1) & (np.char.str_len(s) > 0)
    if simple.any():
        part = np.char.partition(s[simple], '.')
        ip, frac = part[:, 0], part[:, 2]
        neg = np.char.startswith(ip, '-')
        ip = np.char.lstrip(ip, '-+')
        ip = np.where(np.char.str_len(ip) == 0, '0', ip)
        # the fraction padded to the unit's digits plus one (casting to a shorter string dtype
        # truncates), rounded half up on that extra digit
        padded = np.ascontiguousarray(np.char.ljust(frac, digits + 1, '0').astype(f'U{digits + 1}'))
        chars = padded.view('U1').reshape(-1, digits + 1)
        keep = padded.astype(f'U{digits}') if digits else np.full(padded.shape, '0')
        keep = np.where(np.char.str_len(keep) == 0, '0', keep)
        whole = (ip.astype(np.int64) * scale + keep.astype(np.int64)
                 + (chars[:, digits].astype(np.int64) >= 5))
        out[simple] = np.where(neg, -whole, whole)
    other = ~simple
    if other.any():
        vals = np.empty(int(other.sum()))
        for i, v in enumerate(s[other].tolist()):
            try:
                vals[i] = float(v)
            except ValueError:
                raise ValueError(int(np.flatnonzero(other)[i])) from None
        if not np.all(np.isfinite(vals)):
            raise ValueError(int(np.flatnonzero(other)[np.flatnonzero(~np.isfinite(vals))[0]]))
        out[other] = np.round(vals * scale).astype(np.int64)
    return out


def _split(line: str, delimiter: str | None) -> list[str]:
    return [t.strip() for t in line.split(delimiter)] if delimiter else line.split()


def _has_comma(path: Path) -> bool:
    with open(path, 'rb') as f:
        while chunk := f.read(1 << 20):
            if b',' in chunk:
                return True
    return False


def _scan_for_error(path: Path, first_data_line: int, names: Sequence[str],
                    delimiter: str | None, commas: bool = False) -> TableError:
    """The first line that does not hold one number per column, as a :class:`TableError`."""
    k = len(names)
    with open(path, encoding='utf-8', errors='replace') as f:
        for no, text in enumerate(f, 1):
            if no < first_data_line:
                continue
            s = text.replace(',', ' ').strip() if commas else text.strip()
            if not s or s.startswith('#'):
                continue
            tokens = _split(s.split('#', 1)[0], delimiter)
            if len(tokens) < k:
                missing = ', '.join(names[len(tokens):])
                return TableError(f'{path}:{no}: {len(tokens)} columns, expected {k}: missing '
                                  f'{missing}')
            if len(tokens) > k:
                return TableError(f'{path}:{no}: {len(tokens)} columns, expected {k} '
                                  f'({", ".join(names)})')
            for name, tok in zip(names, tokens):
                try:
                    float(tok)
                except ValueError:
                    return TableError(f'{path}:{no}: column {name}: cannot read {tok!r} as a '
                                      'number')
    return TableError(f'{path}: cannot read the table')


def read_table(path: str | Path, *, header: bool, names: Sequence[str] | None = None,
               min_columns: int = 1, any_separator: bool = False,
               text_columns: Sequence[str] | Callable[[list], Sequence[str]] = ()
               ) -> tuple[Table, dict]:
    """Read a numeric table.

    Parameters
    ----------
    path : path
        The file.
    header : bool
        The first non-comment line holds the column names (comma- or whitespace-separated).
    names : sequence of str, optional
        Column names of a header-less table (leading columns; fewer or more in the file is an error
        unless the file has more and ``names`` covers only the leading ones: extra columns then go
        under ``c<k>``). Without ``names`` a header-less table gets ``c1``, ``c2``, ...
    min_columns : int
        Fewer columns than this in the first data row is an error naming the line.
    any_separator : bool
        Commas, spaces and tabs all separate numbers, also mixed on one line (KF-GINS's loader);
        otherwise a file with a comma on its first data line is comma-separated.
    text_columns : sequence of str, or a callable of the column names giving them
        Columns also returned as their text (for :func:`time_to_ns`), in the second return value.

    Returns
    -------
    (Table, dict)
        The table (every value finite: a NaN or Inf is a :class:`TableError` naming line and
        column) and ``{name: text array}`` of ``text_columns``.
    """
    path = Path(path)
    if not path.is_file():
        raise TableError(f'{path}: no such file')
    meta: dict[str, str] = {}
    header_names: list[str] | None = None
    header_line = 0
    first_data = None
    first_tokens: list[str] = []
    delimiter: str | None = None
    with open(path, encoding='utf-8', errors='replace') as f:
        for no, text in enumerate(f, 1):
            s = text.strip()
            if not s:
                continue
            if s.startswith('#'):
                m = _META.match(s)
                if m and header_names is None and first_data is None:
                    meta[m.group(1).lower()] = m.group(2)
                continue
            delim = ',' if ',' in s and not any_separator else None
            if any_separator:
                s = s.replace(',', ' ')
            if header and header_names is None:
                header_names = [t for t in _split(s, delim) if t]
                header_line = no
                continue
            first_data, delimiter = no, delim
            first_tokens = _split(s.split('#', 1)[0], delim)
            break
    if header and header_names is None:
        raise TableError(f'{path}: no header line (the column names)')
    if first_data is None:
        raise TableError(f'{path}: no data lines')
    ncol = len(first_tokens)
    if header:
        col_names = list(header_names)
        if len(set(col_names)) != len(col_names):
            dup = next(n for n in col_names if col_names.count(n) > 1)
            raise TableError(f'{path}:{header_line}: column {dup} appears twice in the header')
        if ncol != len(col_names):
            raise TableError(f'{path}:{first_data}: {ncol} columns, the header has '
                             f'{len(col_names)} ({", ".join(col_names)})')
    else:
        given = list(names or [])
        if ncol < min_columns:
            missing = ', '.join(given[ncol:min_columns])
            raise TableError(f'{path}:{first_data}: {ncol} columns, expected at least {min_columns}'
                             + (f': missing {missing}' if missing else ''))
        col_names = (given + [f'c{k + 1}' for k in range(len(given), ncol)])[:ncol]
    if callable(text_columns):
        text_columns = text_columns(col_names)
    skip = first_data - 1
    commas = any_separator and _has_comma(path)

    def lines():
        with open(path, encoding='utf-8', errors='replace') as f:
            for line in f:
                yield line.replace(',', ' ')

    def source():
        return lines() if commas else path

    try:
        data = np.loadtxt(source(), delimiter=delimiter, comments='#', skiprows=skip, ndmin=2,
                          dtype=np.float64, encoding='utf-8')
        texts = {}
        for name in text_columns:
            texts[name] = np.loadtxt(source(), delimiter=delimiter, comments='#', skiprows=skip,
                                     ndmin=1, dtype='S40', usecols=(col_names.index(name),),
                                     encoding='utf-8')
    except ValueError:
        raise _scan_for_error(path, first_data, col_names, delimiter, commas) from None
    if data.shape[1] != ncol:
        raise _scan_for_error(path, first_data, col_names, delimiter, commas)
    table = Table(path, col_names, data, meta, header_line, first_data)
    bad = ~np.isfinite(data)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise table.error(int(row), col_names[col],
                          f'not a finite number ({float(data[row, col])!r})')
    return table, texts
