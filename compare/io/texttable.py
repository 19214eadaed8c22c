"""Text tables: a text/CSV file's lines split into fields, and columns of them read as floats.

What every text log shares (column maps, MRCLAM): a UTF-8 byte-order mark is
dropped; blank and comment lines are skipped; quotes around a delimited field
are dropped; a row whose value fields are all empty (a wide table's slower
sensor) gives no sample. An empty file, a delimiter that does not split the
file's lines, a header of numbers, a short line, an empty value beside filled
ones or a field that is not a number is a LogError naming the file (and the
line and column). Rows are then cleaned
as a bag's samples are: sorted by stamp, non-finite rows, exact duplicates and
repeated stamps dropped, each counted by reason.
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from compare.io.files import read_text
from fusion.errors import LogError

logger = logging.getLogger(__name__)

WHITESPACE = "whitespace"
BOM = "\ufeff"
#: delimiters tried when the configured one does not split a line (to name the one the file uses)
CANDIDATE_DELIMITERS = (",", ";", "\t", "|", WHITESPACE)

Column = int | str  # from 1, or a header name


def describe_delimiter(delimiter: str) -> str:
    return {WHITESPACE: "whitespace", "\t": "tab ('\\t')"}.get(delimiter, repr(delimiter))


def _unquoted(field: str) -> str:
    field = field.strip()
    return field[1:-1].strip() if len(field) >= 2 and field[0] == field[-1] and field[0] in "\"'" else field


def split_fields(line: str, delimiter: str) -> list[str]:
    """The fields of one stripped line: split at runs of whitespace, or at each delimiter (fields stripped of
    blanks and of one pair of enclosing quotes, as spreadsheets and pandas write them)."""
    return line.split() if delimiter == WHITESPACE else [_unquoted(f) for f in line.split(delimiter)]


def _other_delimiter(line: str, delimiter: str) -> tuple[str, int] | None:
    """(delimiter, field count) of the candidate that splits line into the most fields (at least 2), if any."""
    best: tuple[str, int] | None = None
    for cand in CANDIDATE_DELIMITERS:
        if cand == delimiter:
            continue
        n = len(split_fields(line, cand))
        if n >= 2 and (best is None or n > best[1]):
            best = (cand, n)
    return best


def _check_delimiter(path: Path, lineno: int, line: str, delimiter: str, what: str) -> None:
    """A line the configured delimiter leaves whole, but another splits, is a LogError naming both."""
    if len(split_fields(line, delimiter)) > 1:
        return
    other = _other_delimiter(line, delimiter)
    if other is not None:
        raise LogError(f"{path}:{lineno}: the {what} has no {describe_delimiter(delimiter)} delimiter but splits "
                       f"into {other[1]} fields at {describe_delimiter(other[0])}: set delimiter: "
                       f"{other[0] if other[0] == WHITESPACE else repr(other[0])} (the line: {line[:80]!r})")


@dataclass(frozen=True)
class TextLines:
    """The data lines of one file: (line number, fields) after comments and blanks; header names if any."""

    path: Path
    lines: list[tuple[int, list[str]]]
    names: tuple[str, ...] | None


def split_lines(path: Path, delimiter: str, comment: str, header: bool) -> TextLines:
    """The file's lines split into fields (see the module docstring for what is an error)."""
    text = read_text(path)
    if text.startswith(BOM):
        text = text[len(BOM):]
    out: list[tuple[int, list[str]]] = []
    names = None
    content = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or (comment and stripped.startswith(comment)):
            continue
        content += 1
        if content == 1 or (content == 2 and header):  # the header line and the first data line
            _check_delimiter(path, lineno, stripped, delimiter, "header line" if header and names is None else "line")
        fields = split_fields(stripped, delimiter)
        if header and names is None:
            if all(_is_float(f) for f in fields) and any("." in f for f in fields):  # data, not names
                raise LogError(f"{path}:{lineno}: header: true, but the first line that is not a comment holds "
                               f"numbers ({stripped[:60]!r}): is the header line commented out (comment: "
                               f"{comment!r}), or is there no header (header: false, columns by number)?")
            names = tuple(fields)
            continue
        out.append((lineno, fields))
    if not out:
        why = ("the file is empty" if not text.strip() else "only the header line" if names is not None
               else "only comments and blank lines")
        raise LogError(f"{path}: no data lines ({why})")
    return TextLines(path, out, names)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _not_a_number_hint(text: str, delimiter: str) -> str:
    other = next((c for c in CANDIDATE_DELIMITERS[:-1] if c != delimiter and c in text), None)
    if other is None:
        return ""
    comma = " (decimal commas are not read: write decimal points)" if other == "," else ""
    return f"; it holds {describe_delimiter(other)}: is that the delimiter?{comma}"


def iso_seconds(text: str) -> float:
    """An ISO 8601 date-time ("2024-05-01 12:00:00.25", "...T...Z", "...+02:00") as Unix seconds; without an
    offset, UTC. ValueError when it is not one."""
    when = datetime.fromisoformat(text)
    if when.tzinfo is None:
        when = when.replace(tzinfo=UTC)
    return (when - _EPOCH).total_seconds()


_EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def _parse(text: str, date: bool) -> float:
    return iso_seconds(text) if date else float(text)


def _parses(text: str, date: bool) -> bool:
    try:
        _parse(text, date)
    except ValueError:
        return False
    return True


def read_columns(lines: TextLines, wanted: Sequence[tuple[str, Column]], line_type: str | None = None,
                 fields: int | None = None, delimiter: str = WHITESPACE, context: str = "",
                 dates: Collection[str] = ()) -> np.ndarray:
    """The wanted columns (name, column from 1 or header name) of the matching lines as floats, (N, len(wanted)).

    dates: the names of wanted columns that hold ISO 8601 date-times (read as
    Unix seconds, ``iso_seconds``). A line with another number of fields than
    ``fields``, one too short for a wanted column, or a wanted field that is
    not a number (or date-time) is a LogError naming the file, the line and
    the column (and ``context``, e.g. the source).
    """
    is_date = [name in dates for name, _ in wanted]
    path = lines.path
    ctx = f" ({context})" if context else ""
    index = []
    for name, col in wanted:
        if isinstance(col, str):
            if lines.names is None or col not in lines.names:
                raise LogError(f"{path}: no column named {col!r} ({name}); the header has "
                               f"{', '.join(lines.names or ()) or 'no names'}{ctx}")
            index.append(lines.names.index(col))
        else:
            index.append(col - 1)
    need = max(index) + 1
    rows = []
    for lineno, f in lines.lines:
        if line_type is not None and f[0] != line_type:
            continue
        if len(index) > 1 and all(i < len(f) and f[i] == "" for i in index[1:]):
            continue  # a wide table's row without this source's values (a slower sensor's empty cells)
        if fields is not None and len(f) != fields:
            what = f"{line_type} lines" if line_type else "lines"
            raise LogError(f"{path}:{lineno}: expected {fields} fields ({what}), got {len(f)}{ctx}")
        if len(f) < need:
            j = next(j for j, i in enumerate(index) if i >= len(f))
            raise LogError(f"{path}:{lineno}, column {index[j] + 1} ({wanted[j][0]}): missing; the line has "
                           f"{len(f)} fields{ctx}")
        try:
            rows.append([_parse(f[i], d) for i, d in zip(index, is_date)])
        except ValueError:
            j = next(j for j, i in enumerate(index) if not _parses(f[i], is_date[j]))
            if is_date[j] and f[index[j]] != "":
                raise LogError(f"{path}:{lineno}, column {index[j] + 1} ({wanted[j][0]}): not an ISO 8601 date-time "
                               f"(units: iso8601): {f[index[j]]!r}{ctx}") from None
            if f[index[j]] == "":
                raise LogError(f"{path}:{lineno}, column {index[j] + 1} ({wanted[j][0]}): empty, while other "
                               f"columns of the row are not (a row gives all of a source's values or none)"
                               f"{ctx}") from None
            raise LogError(f"{path}:{lineno}, column {index[j] + 1} ({wanted[j][0]}): not a number: "
                           f"{f[index[j]]!r}{_not_a_number_hint(f[index[j]], delimiter)}{ctx}") from None
    if not rows:
        which = f" of type {line_type!r}" if line_type else ""
        raise LogError(f"{path}: no data lines{which}{ctx}")
    return np.asarray(rows, dtype=float)


def read_table(path: str | Path, columns: int, names: tuple[str, ...]) -> np.ndarray:
    """Numeric rows of a whitespace-separated text file with exactly ``columns`` fields, ``#`` lines skipped."""
    lines = split_lines(Path(path), WHITESPACE, "#", False)
    return read_columns(lines, [(n, i + 1) for i, n in enumerate(names)], fields=columns)


def clean_rows(data: np.ndarray, where: str, names: tuple[str, ...]) -> tuple[np.ndarray, dict[str, int]]:
    """Sort by column 0, drop non-finite rows, exact duplicates and repeated stamps (keep first)."""
    dropped: dict[str, int] = {}
    finite = np.all(np.isfinite(data), axis=1)
    if not np.all(finite):
        bad_cols = [names[j] for j in range(data.shape[1]) if not np.all(np.isfinite(data[:, j]))]
        dropped["non-finite " + "/".join(bad_cols)] = int(np.count_nonzero(~finite))
        logger.warning("%s: field(s) %s: dropped %d rows with NaN or infinite values", where, ", ".join(bad_cols),
                       int(np.count_nonzero(~finite)))
        data = data[finite]
    order = np.argsort(data[:, 0], kind="stable")
    if np.any(order != np.arange(order.size)):
        logger.warning("%s: %d rows out of time order; sorted", where, int(np.count_nonzero(order != np.arange(order.size))))
        data = data[order]
    if data.shape[0] > 1:
        same = np.concatenate([[False], np.diff(data[:, 0]) == 0])
        if np.any(same):
            prev_equal = np.concatenate([[False], np.all(data[1:] == data[:-1], axis=1)])
            exact = int(np.count_nonzero(same & prev_equal))
            conflict = int(np.count_nonzero(same & ~prev_equal))
            if exact:
                dropped["duplicate row"] = exact
            if conflict:
                dropped["conflicting duplicate stamp"] = conflict
            logger.warning("%s: field %s: dropped %d rows repeating an earlier time (%d exact duplicates, %d with "
                           "other values; the first row of each time is kept)", where, names[0], exact + conflict,
                           exact, conflict)
            data = data[~same]
    if data.shape[0] == 0:
        raise LogError(f"{where}: no usable rows")
    return data, dropped
