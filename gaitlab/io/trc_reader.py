"""OpenSim / Motion Analysis TRC marker files -> :class:`~gaitlab.capture.model.Capture`.

A TRC file is tab-separated text::

    PathFileType  4  (X/Y/Z)  name.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame ...
    60.00     60.00       151        41          mm     60.00         1                  ...
    Frame#  Time  R.ASIS  <tab>  <tab>  L.ASIS ...      (one name per X/Y/Z triple)
            X1    Y1      Z1     X2 ...
    <blank line, optional>
    1  0.000  617.2  1055.3  170.8  ...

An empty cell is a missing sample.  Coordinates are converted from ``Units`` to metres
here, at the boundary; the lab axes are left as the file gives them (``lab_frame`` None:
:func:`gaitlab.capture.lab_frame.detect_lab_frame` finds them).
"""

from __future__ import annotations

import hashlib
import io
import re
from pathlib import Path

import numpy as np

from gaitlab.capture.model import Capture, CaptureMetadata, Markers
from gaitlab.errors import CaptureReadError
from gaitlab.io._decimals import marker_block, parse_decimal_table, parse_tabbed_with_blanks
from gaitlab.io.labels import clean_labels

__all__ = ["read_trc", "read_text", "LENGTH_UNITS"]

#: Length units a text capture may declare, and their size in metres.
LENGTH_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0, "meters": 1.0, "millimeters": 1e-3}

# An empty (or blank) tab-separated cell: at a line start or after a tab, up to the next
# tab or the line end.  Filled with "nan" so numpy's C parser reads the whole block.
_EMPTY_CELL = re.compile(r"(?m)(^|\t)[ ]*(?=\t|$)")


def read_text(path: str | Path, digest: bool = True) -> tuple[str, str]:
    """Return the text of ``path`` and the SHA-256 of its bytes (``""`` when ``digest``
    is False: a caller that does not record it need not hash the file).

    Raises CaptureReadError for a missing, empty or binary file.  UTF-8 is tried first,
    Latin-1 (which decodes any byte) second, so an odd accented label does not stop us.
    """
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise CaptureReadError(path, f"cannot open the file ({exc.strerror or exc})") from None
    if not raw or raw.isspace():  # raw.strip() empty, without copying the bytes
        raise CaptureReadError(path, "the file is empty")
    if b"\x00" in raw[:65536]:
        raise CaptureReadError(path, "binary data (NUL bytes): not a text file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text, (hashlib.sha256(raw).hexdigest() if digest else "")


def _split_header(line: str) -> list[str]:
    cells = line.split("\t") if "\t" in line else line.split()
    return [c.strip() for c in cells]


def _parse_header(path: str | Path, lines: list[str]) -> dict[str, str]:
    first = lines[0].strip()
    if not first.startswith("PathFileType"):
        raise CaptureReadError(
            path, f"line 1: not a TRC file (expected 'PathFileType ...', found {first[:40]!r})"
        )
    if len(lines) < 5:
        raise CaptureReadError(
            path, f"only {len(lines)} line(s): a TRC file needs 5 header lines before its data"
        )
    keys = [k for k in _split_header(lines[1]) if k]
    values = _split_header(lines[2])
    header = dict(zip(keys, values, strict=False))
    for key in ("DataRate", "NumFrames", "NumMarkers", "Units"):
        if key not in header:
            raise CaptureReadError(path, f"line 2: the header has no {key} field")
        if not header[key]:
            raise CaptureReadError(path, f"line 3: the header gives no value for {key}")
    return header


def _header_number(path: str | Path, header: dict[str, str], key: str, kind: type) -> float:
    text = header[key]
    try:
        value = float(text)
    except ValueError:
        raise CaptureReadError(path, f"line 3: {key} is {text!r}, not a number") from None
    if kind is int:
        if value != int(value) or value < 0:
            raise CaptureReadError(path, f"line 3: {key} is {text!r}, not a whole number")
        return int(value)
    if not np.isfinite(value) or value <= 0:
        raise CaptureReadError(path, f"line 3: {key} is {text!r}, not a positive number")
    return value


def _marker_names(path: str | Path, line: str, n_markers: int) -> list[str]:
    cells = line.split("\t") if "\t" in line else line.split()
    cells = [c.strip() for c in cells]
    names_area = cells[2:]
    named = [c for c in names_area if c]
    if len(named) != n_markers:
        raise CaptureReadError(
            path, f"line 4: the header says NumMarkers {n_markers} but {len(named)} marker "
            "names are listed"
        )
    if "\t" in line:
        # Tab layout: one name on the first column of each X/Y/Z triple.
        names = [names_area[3 * k] if 3 * k < len(names_area) else "" for k in range(n_markers)]
        if [n for n in names if n] != named:
            raise CaptureReadError(
                path, "line 4: marker names are not on the first column of their X/Y/Z triple"
            )
        return names
    return named


def _fill_empty_cells(block: str) -> str:
    """Write ``nan`` into the empty cells of a tab-separated block (fast str.replace;
    two passes catch runs of empty cells, whose tabs overlap)."""
    if "\t\t" in block:
        block = block.replace("\t\t", "\tnan\t").replace("\t\t", "\tnan\t")
    if "\n\t" in block or block.startswith("\t"):
        block = ("nan" if block.startswith("\t") else "") + block.replace("\n\t", "\nnan\t")
    if "\t\n" in block or block.endswith("\t"):
        block = block.replace("\t\n", "\tnan\n") + ("nan" if block.endswith("\t") else "")
    return block


def _parse_block(block: str, sep: str | None, n_cols: int | None = None) -> np.ndarray:
    if n_cols is not None:  # plain decimals: the compiled parser, the same values
        data = parse_decimal_table(block, n_cols, tabs=sep == "\t")
        if data is not None:
            return data
    return np.loadtxt(io.StringIO(block), delimiter=sep, dtype=float, ndmin=2, comments=None)


def _first_bad_cell(
    path: str | Path, rows: list[str], line_numbers: list[int], sep: str | None,
    columns: list[str],
) -> CaptureReadError:
    """Locate the first cell that is not a number (slow path, only after a failure)."""
    for row, line_no in zip(rows, line_numbers, strict=True):
        cells = row.split(sep)
        for j, cell in enumerate(cells):
            c = cell.strip()
            if not c or c.lower() == "nan":
                continue
            try:
                float(c)
            except ValueError:
                where = columns[j] if j < len(columns) else f"column {j + 1}"
                return CaptureReadError(
                    path, f"line {line_no}, column {j + 1} ({where}): {c[:30]!r} is not a number"
                )
    return CaptureReadError(path, "the data rows hold cells that are not numbers")


def _column_names(marker_names: list[str]) -> list[str]:
    cols = ["Frame#", "Time"]
    for name in marker_names:
        cols += [f"{name} X", f"{name} Y", f"{name} Z"]
    return cols


def _read_rows(
    path: str | Path, lines: list[str], first_line: int, n_cols: int, columns: list[str]
) -> np.ndarray:
    """Parse the data lines (``lines`` start at 0-based line ``first_line``) into a float
    array ``(n_rows, n_cols)``, NaN for empty cells; ragged or non-numeric rows raise."""
    numbered = [(i + first_line + 1, ln.rstrip("\r")) for i, ln in enumerate(lines)]
    numbered = [(no, ln) for no, ln in numbered if ln.strip()]
    if not numbered:
        return np.empty((0, n_cols))
    line_numbers = [no for no, _ in numbered]
    rows = [ln for _, ln in numbered]
    tabbed = "\t" in rows[0]
    if tabbed:
        counts = np.fromiter((r.count("\t") for r in rows), dtype=np.int64, count=len(rows)) + 1
        # Many writers end each row with a tab: extra cells are fine when they are blank.
        for i in np.flatnonzero(counts > n_cols):
            stripped = rows[i].rstrip("\t ")
            n = stripped.count("\t") + 1
            if n <= n_cols:
                rows[i] = stripped + "\t" * (n_cols - n)
                counts[i] = n_cols
        bad = np.flatnonzero(counts != n_cols)
        if bad.size:
            i = int(bad[0])
            raise CaptureReadError(
                path, f"line {line_numbers[i]}: expected {n_cols} columns, found {counts[i]}"
            )
        block = _fill_empty_cells("\n".join(rows))
        sep: str | None = "\t"
    else:
        counts = np.fromiter((len(r.split()) for r in rows), dtype=np.int64, count=len(rows))
        bad = np.flatnonzero(counts != n_cols)
        if bad.size:
            i = int(bad[0])
            raise CaptureReadError(
                path, f"line {line_numbers[i]}: expected {n_cols} columns, found {counts[i]}"
            )
        block = "\n".join(rows)
        sep = None
    try:
        data = _parse_block(block, sep, n_cols)
    except ValueError:
        if sep is None:
            raise _first_bad_cell(path, rows, line_numbers, sep, columns) from None
        try:  # blank cells holding spaces: the slower, thorough fill
            data = _parse_block(_EMPTY_CELL.sub(r"\1nan", block), sep)
        except ValueError:
            raise _first_bad_cell(path, rows, line_numbers, sep, columns) from None
    if data.shape != (len(rows), n_cols):
        raise CaptureReadError(
            path, f"read {data.shape[0]} rows of {data.shape[1]} columns, expected "
            f"{len(rows)} rows of {n_cols}"
        )
    return data


def read_trc(path: str | Path) -> Capture:
    """Read a TRC marker file; positions in metres, original lab axes, NaN for gaps.

    Checks NumMarkers against the labels row and NumFrames against the data rows; a
    ragged row, a cell that is not a number or a missing header line raises
    :class:`~gaitlab.errors.CaptureReadError` naming the line.
    """
    text, sha = read_text(path)
    # The five header lines, then the data rows as one block.
    lines = text.split("\n", 5)
    header = _parse_header(path, lines)
    rate = _header_number(path, header, "DataRate", float)
    n_frames = _header_number(path, header, "NumFrames", int)
    n_markers = _header_number(path, header, "NumMarkers", int)
    units = header["Units"].strip()
    if units.lower() not in LENGTH_UNITS:
        raise CaptureReadError(
            path, f"line 3: Units {units!r} is not a length unit gaitlab knows "
            f"({', '.join(sorted(LENGTH_UNITS))})"
        )
    if n_markers == 0:
        raise CaptureReadError(path, "line 3: NumMarkers is 0, the file holds no markers")
    scale = LENGTH_UNITS[units.lower()]

    raw_names = _marker_names(path, lines[3], n_markers)
    n_cols = 2 + 3 * n_markers
    body = lines[5] if len(lines) > 5 else ""
    # The usual layout goes straight to the compiled parser; anything it does not take
    # (ragged rows, other text, exponents) is read row by row, with its error messages.
    if "\t" in body:
        data = parse_tabbed_with_blanks(body, n_cols)
    else:
        data = parse_decimal_table(body, n_cols)
    if data is None:
        data = _read_rows(path, body.split("\n"), 5, n_cols, _column_names(raw_names))
    if data.shape[0] != n_frames:
        raise CaptureReadError(
            path, f"the header says NumFrames {n_frames} but {data.shape[0]} data rows were "
            "found" + (" (truncated file?)" if data.shape[0] < n_frames else "")
        )

    # A marker sample is missing as a whole: one empty coordinate blanks all three.
    # (compiled: data[:, 2:].reshape(n_frames, n_markers, 3) * scale, then
    # positions[~np.all(np.isfinite(positions), axis=2)] = np.nan; the same values)
    positions = marker_block(np.ascontiguousarray(data, dtype=float), 2, n_markers,
                             float(scale))

    warnings: list[str] = []
    labels, label_warnings = clean_labels(raw_names)
    warnings += label_warnings
    start_time = 0.0
    if n_frames:
        times = data[:, 1]
        frames = data[:, 0]
        if np.isfinite(times[0]):
            start_time = float(times[0])
        elif np.isfinite(frames[0]):
            start_time = float(frames[0] - 1) / rate
        if n_frames > 1:
            steps = np.diff(times)
            steps = steps[np.isfinite(steps)]
            if steps.size and abs(float(np.median(steps)) * rate - 1.0) > 0.05:
                warnings.append(
                    f"the Time column steps {np.median(steps):.4g} s but DataRate is "
                    f"{rate:g} Hz; times follow DataRate"
                )

    metadata = CaptureMetadata(
        source_path=str(path),
        sha256=sha,
        file_format="trc",
        extra={
            "trc_header": dict(header),
            "units": units,
            "first_frame": int(data[0, 0]) if n_frames and np.isfinite(data[0, 0]) else None,
        },
    )
    markers = Markers(
        positions=positions, labels=labels, raw_labels=tuple(raw_names), rate_hz=float(rate),
        start_time_s=start_time,
    )
    return Capture(metadata=metadata, markers=markers, warnings=tuple(warnings))
