"""TRC markers, OpenSim tables and ground-reaction files, on the real OpenSim gait2354 data."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np
import pytest

from gaitlab.errors import CaptureReadError
from gaitlab.io.mot_reader import (
    find_force_sets,
    read_external_loads,
    read_grf_file,
    read_opensim_motion,
    read_opensim_table,
)
from gaitlab.io.trc_reader import read_trc


@pytest.fixture(scope="module")
def gait(shared_data: Path) -> Path:
    return shared_data / "opensim-gait2354"


@pytest.fixture(scope="module")
def walk(gait: Path):
    return read_trc(gait / "subject01_walk1.trc")


@pytest.fixture(scope="module")
def grf(gait: Path):
    return read_grf_file(gait / "subject01_walk1_grf.mot", gait / "subject01_walk1_grf.xml")


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _trc_text(rows: list[list[str]], names=("A", "B"), units="mm", n_frames=None,
              sep="\t", trailing=""):
    n = len(names)
    head = [
        f"PathFileType{sep}4{sep}(X/Y/Z){sep}x.trc",
        sep.join(["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units"]),
        sep.join(["100", "100", str(len(rows) if n_frames is None else n_frames), str(n), units]),
        sep.join(["Frame#", "Time"] + [c for nm in names for c in (nm, "", "")]),
        sep.join(["", ""] + [f"{a}{i + 1}" for i in range(n) for a in "XYZ"]),
        "",
    ]
    return "\n".join(head + [sep.join(r) + trailing for r in rows]) + "\n"


# ------------------------------------------------------------------------------ TRC
def test_walk_trc_markers_in_metres(walk, gait):
    m = walk.markers
    assert m.positions.shape == (151, 41, 3)
    assert m.rate_hz == 60.0 and m.start_time_s == 0.0
    assert m.labels[:3] == ("R.ASIS", "L.ASIS", "V.Sacral") and m.labels[-1] == "Top.Head"
    assert m.raw_labels == m.labels
    # First cell of the file: 617.247620 1055.275020 170.781980 mm.
    np.testing.assert_allclose(m["R.ASIS"][0], [0.61724762, 1.05527502, 0.17078198])
    assert np.all(np.isfinite(m.positions))
    heights = m.positions[..., 1]  # Y is up in this file
    assert 0.0 < heights.min() < 0.1 and 1.7 < heights.max() < 1.9
    assert 1.7 < np.median(m["Top.Head"][:, 1]) < 1.9
    np.testing.assert_allclose(m.time[-1], 150 / 60)
    assert walk.lab_frame is None and walk.metadata.file_format == "trc"
    assert walk.metadata.sha256 == hashlib.sha256(
        (gait / "subject01_walk1.trc").read_bytes()).hexdigest()
    assert walk.metadata.extra["units"] == "mm" and walk.metadata.extra["first_frame"] == 1


def test_static_trc_has_the_walking_marker_set(gait, walk):
    static = read_trc(gait / "subject01_static.trc")
    assert static.markers.positions.shape == (300, 49, 3)
    assert set(walk.markers.labels) <= set(static.markers.labels)
    # Standing still: the pelvis moves by millimetres over 5 s.
    assert np.ptp(static.markers["V.Sacral"], axis=0).max() < 0.02


def test_trc_units_empty_cells_and_trailing_tabs(tmp_path):
    rows = [["1", "0.00", "1", "2", "3", "4", "5", "6"],
            ["2", "0.01", "", "", "", "4", "5", "6"],
            ["3", "0.02", "1", "2", "3", "", "", ""]]
    for units, scale in (("mm", 1e-3), ("m", 1.0), ("cm", 1e-2)):
        c = read_trc(_write(tmp_path, f"u_{units}.trc", _trc_text(rows, units=units,
                                                                  trailing="\t")))
        p = c.markers.positions
        np.testing.assert_allclose(p[0], np.array([[1, 2, 3], [4, 5, 6]]) * scale)
        assert np.all(np.isnan(p[1, 0])) and np.all(np.isnan(p[2, 1]))
        assert np.isfinite(p[1, 1]).all() and c.markers.rate_hz == 100.0
    # One empty coordinate blanks the whole sample.
    rows[0][3] = ""
    c = read_trc(_write(tmp_path, "one.trc", _trc_text(rows)))
    assert np.all(np.isnan(c.markers.positions[0, 0]))


def test_trc_whitespace_separated(tmp_path):
    rows = [["1", "0.5", "1", "2", "3"], ["2", "0.51", "1", "2", "3"]]
    c = read_trc(_write(tmp_path, "ws.trc", _trc_text(rows, names=("A",), sep="  ")))
    assert c.markers.positions.shape == (2, 1, 3) and c.markers.start_time_s == 0.5


def test_trc_ragged_row_names_the_line_quickly(gait, tmp_path):
    lines = (gait / "subject01_walk1.trc").read_text().split("\n")
    cells = lines[16].split("\t")
    lines[16] = "\t".join(cells[:100])  # line 17: 100 of its 125 cells (+ trailing tab)
    with pytest.raises(CaptureReadError, match=r"line 17: expected 125 columns, found 100"):
        read_trc(_write(tmp_path, "ragged.trc", "\n".join(lines)))
    # The same fault at the end of a 15 000-row file is found as fast.
    data = [ln for ln in (gait / "subject01_walk1.trc").read_text().split("\n")[6:] if ln]
    big = lines[:6] + data * 100
    big[2] = big[2].replace("151", "15100")
    big[15000] = "\t".join(big[15000].split("\t")[:98])
    path = _write(tmp_path, "big_ragged.trc", "\n".join(big))
    t0 = time.perf_counter()
    with pytest.raises(CaptureReadError, match=r"line 15001: expected 125 columns, found 98"):
        read_trc(path)
    assert time.perf_counter() - t0 < 5.0


def test_trc_non_numeric_cell(gait, tmp_path):
    lines = (gait / "subject01_walk1.trc").read_text().split("\n")
    cells = lines[8].split("\t")
    cells[4] = "12,5"
    lines[8] = "\t".join(cells)
    with pytest.raises(CaptureReadError, match=r"line 9, column 5 \(R.ASIS Z\): '12,5'"):
        read_trc(_write(tmp_path, "nan.trc", "\n".join(lines)))


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda ls: ls[:2], r"only 2 line\(s\)"),
        (lambda ls: [ls[0], ls[1].replace("NumMarkers", "Markers")] + ls[2:],
         r"line 2: the header has no NumMarkers field"),
        (lambda ls: [ls[0], ls[1], ls[2].replace("\t41\t", "\t40\t")] + ls[3:],
         r"NumMarkers 40 but 41 marker names"),
        (lambda ls: [ls[0], ls[1], ls[2].replace("mm", "in")] + ls[3:], r"Units 'in'"),
        (lambda ls: [ls[0], ls[1], ls[2].replace("60.00", "fast", 1)] + ls[3:],
         r"DataRate is 'fast'"),
        (lambda ls: ls[:-12], r"NumFrames 151 but 140 data rows.*truncated"),
        (lambda ls: ["Frame#\tTime"] + ls[1:], r"line 1: not a TRC file"),
    ],
)
def test_trc_bad_headers(gait, tmp_path, edit, message):
    lines = (gait / "subject01_walk1.trc").read_text().split("\n")
    with pytest.raises(CaptureReadError, match=message) as info:
        read_trc(_write(tmp_path, "bad.trc", "\n".join(edit(lines))))
    assert str(tmp_path / "bad.trc") in str(info.value)


def test_trc_empty_random_and_missing(tmp_path):
    empty = _write(tmp_path, "empty.trc", "")
    with pytest.raises(CaptureReadError, match="empty"):
        read_trc(empty)
    blank = _write(tmp_path, "blank.trc", "\n \n\t\n")
    with pytest.raises(CaptureReadError, match="empty"):
        read_trc(blank)
    noise = tmp_path / "noise.trc"
    noise.write_bytes(np.random.default_rng(7).bytes(50_000))
    with pytest.raises(CaptureReadError):
        read_trc(noise)
    text_noise = tmp_path / "text_noise.trc"
    text_noise.write_bytes(bytes(np.random.default_rng(8).integers(32, 127, 20_000,
                                                                   dtype=np.uint8)))
    with pytest.raises(CaptureReadError, match="not a TRC file"):
        read_trc(text_noise)
    with pytest.raises(CaptureReadError, match="cannot open"):
        read_trc(tmp_path / "absent.trc")


# ------------------------------------------------------------------------------ tables
def test_opensim_table_reads_grf_mot(gait):
    columns, data, header = read_opensim_table(gait / "subject01_walk1_grf.mot")
    assert len(columns) == 19 and columns[0] == "time" and columns[1] == "ground_force_vx"
    assert data.shape == (1501, 19)
    assert header["nRows"] == "1501" and header["name"] == "subject01_walk1_grf.mot"
    np.testing.assert_allclose(data[[0, -1], 0], [0.0, 2.5])


def test_ik_and_id_tables(gait):
    ik = read_opensim_motion(gait / "subject01_walk1_ik.mot")
    assert ik.data.shape == (73, 24) and ik.in_degrees is True
    np.testing.assert_allclose(ik.time[[0, -1]], [0.4, 1.6])
    assert "Angles are in degrees" in ik.header["comments"]
    knee = ik["knee_angle_r"]  # degrees; OpenSim knee flexion is negative
    assert knee.min() < -60 and knee.max() > -5
    assert 0.55 < np.mean(ik["pelvis_tx"]) < 0.65  # treadmill: the pelvis stays near 0.6 m
    ident = read_opensim_motion(gait / "opensim_inverse_dynamics.sto")
    assert ident.data.shape == (73, 24) and ident.in_degrees is False
    ankle = ident["ankle_angle_r_moment"]  # N·m, plantarflexion negative
    assert -160 < ankle.min() < -90
    with pytest.raises(KeyError, match="no column 'nope'"):
        ident["nope"]


MOT = """test.mot
version=1
nRows={n}
nColumns=3
endheader
time\ta\tb
{rows}
"""


@pytest.mark.parametrize(
    "rows, n, message",
    [
        ("0\t1\t2\n0.1\t1\n0.2\t1\t2", 3, r"line 8: expected 3 columns, found 2"),
        ("0\t1\t2\n0.1\tx1\t2", 2, r"line 8, column 2 \(a\): 'x1' is not a number"),
        ("0\t1\t2\n0.1\t1\t2", 5, r"nRows=5 but 2 data rows.*truncated"),
    ],
)
def test_table_errors(tmp_path, rows, n, message):
    with pytest.raises(CaptureReadError, match=message):
        read_opensim_table(_write(tmp_path, "t.mot", MOT.format(n=n, rows=rows)))


def test_table_without_endheader_or_bytes(tmp_path):
    with pytest.raises(CaptureReadError, match="no 'endheader'"):
        read_opensim_table(_write(tmp_path, "t.mot", "time\ta\n0\t1\n"))
    with pytest.raises(CaptureReadError, match="empty"):
        read_opensim_table(_write(tmp_path, "e.mot", ""))
    noise = tmp_path / "noise.sto"
    noise.write_bytes(np.random.default_rng(3).bytes(10_000))
    with pytest.raises(CaptureReadError):
        read_opensim_table(noise)
    spaced = MOT.format(n=2, rows="   0.0    1.0   2.0\n   0.1    1.5   2.5").replace(
        "time\ta\tb", "time  a  b")
    columns, data, _ = read_opensim_table(_write(tmp_path, "s.mot", spaced))
    assert columns == ["time", "a", "b"] and data[1, 1] == 1.5


# ------------------------------------------------------------------------------ GRF
def test_grf_with_external_loads(grf, walk):
    right, left = grf
    assert (right.name, right.foot, left.name, left.foot) == ("right", "right", "left", "left")
    for p in grf:
        assert p.plate_type == 0 and p.rate_hz == 600.0 and p.n_samples == 1501
        assert np.all(np.isnan(p.corners))
        peak = p.force[:, 1].max()  # Y up: reaction on the body, ~1.1 body weights
        assert 700 < peak < 900, peak
        assert p.force[:, 1].min() > -1.0  # never pulls the foot down
        cop = p.cop[np.isfinite(p.cop[:, 0])]
        assert np.abs(cop).max() < 2.0 and 0.2 < cop[:, 0].min() and cop[:, 0].max() < 0.9
        unloaded = np.linalg.norm(p.force, axis=1) < p.threshold_n
        assert unloaded.any() and np.all(np.isnan(p.cop[unloaded]))
        assert np.all(np.isfinite(p.cop[~unloaded]))
    np.testing.assert_allclose(right.force[0], [101.5119767, 745.4661142, -47.44870554])
    np.testing.assert_allclose(right.free_moment[0], [0.0, 13.53783445, 0.0])
    np.testing.assert_allclose(left.free_moment[0], [1.5550397, -0.75741936, 6.88030347])
    # The XML's assignment is physical: each plate's COP lies under the foot it names.
    m = walk.markers
    for plate, own, other in ((right, "R", "L"), (left, "L", "R")):
        i = np.clip(np.round((m.time - plate.start_time_s) * plate.rate_hz).astype(int), 0,
                    plate.n_samples - 1)
        cop = plate.cop[i]
        ok = np.isfinite(cop[:, 0])
        assert ok.sum() > 80
        d_own = np.abs(cop[ok] - (m[f"{own}.Heel"][ok] + m[f"{own}.Toe.Tip"][ok]) / 2)
        d_other = np.abs(cop[ok] - (m[f"{other}.Heel"][ok] + m[f"{other}.Toe.Tip"][ok]) / 2)
        assert d_own[:, 2].mean() < 0.05 < 0.12 < d_other[:, 2].mean()
        assert d_own[:, 0].mean() < 0.12 < 0.3 < d_other[:, 0].mean()


def test_grf_sets_from_column_names(gait, grf):
    plain = read_grf_file(gait / "subject01_walk1_grf.mot")
    assert [(p.name, p.foot) for p in plain] == [("ground_force", None), ("1_ground_force", None)]
    for a, b in zip(plain, grf, strict=True):
        np.testing.assert_array_equal(a.force, b.force)
        np.testing.assert_array_equal(a.free_moment, b.free_moment)
        np.testing.assert_array_equal(a.cop, b.cop)
    specs = read_external_loads(gait / "subject01_walk1_grf.xml")
    assert [(s.force_id, s.point_id, s.torque_id, s.body) for s in specs] == [
        ("ground_force_v", "ground_force_p", "ground_torque_", "calcn_r"),
        ("1_ground_force_v", "1_ground_force_p", "1_ground_torque_", "calcn_l"),
    ]


def _grf_text(columns: list[str], n: int = 5, header: str = "", rate: float = 100.0) -> str:
    rng = np.random.default_rng(0)
    data = rng.uniform(-0.5, 0.5, (n, len(columns)))
    data[:, 0] = np.arange(n) / rate
    for j, c in enumerate(columns):
        if c.endswith("vy"):
            data[:, j] = 600.0
    body = "\n".join("\t".join(f"{v:.6f}" for v in row) for row in data)
    return (f"grf\nversion=1\nnRows={n}\nnColumns={len(columns)}\n{header}endheader\n"
            + "\t".join(columns) + "\n" + body + "\n")


def test_grf_gaitlab_and_generic_names(tmp_path):
    cols = ["time"]
    for side in "rl":
        cols += [f"ground_force_{side}_v{a}" for a in "xyz"]
        cols += [f"ground_force_{side}_p{a}" for a in "xyz"]
        cols += [f"ground_torque_{side}_{a}" for a in "xyz"]
    cols += [f"plate3_v{a}" for a in "xyz"] + [f"plate3_p{a}" for a in "xyz"]
    cols += [f"plate3_torque_{a}" for a in "xyz"]
    cols += [f"plate4_v{a}" for a in "xyz"] + [f"plate4_p{a}" for a in "xyz"]
    path = _write(tmp_path, "g.mot", _grf_text(cols))
    specs = find_force_sets(cols)
    assert [(s.name, s.foot, s.torque_id) for s in specs] == [
        ("ground_force_r", "right", "ground_torque_r_"),
        ("ground_force_l", "left", "ground_torque_l_"),
        ("plate3", None, "plate3_torque_"),
        ("plate4", None, None),
    ]
    plates = read_grf_file(path)
    assert [p.foot for p in plates] == ["right", "left", None, None]
    assert plates[0].rate_hz == 100.0
    np.testing.assert_array_equal(plates[3].free_moment, 0.0)
    _, data, _ = read_opensim_table(path)
    np.testing.assert_array_equal(plates[1].cop, data[:, 13:16])
    np.testing.assert_array_equal(plates[2].free_moment, data[:, 25:28])


def test_grf_units_and_faults(tmp_path, gait):
    cols = ["time"] + [f"ground_force_v{a}" for a in "xyz"] + [f"ground_force_p{a}" for a in "xyz"]
    metres = read_grf_file(_write(tmp_path, "m.mot", _grf_text(cols)))[0]
    mm = read_grf_file(_write(tmp_path, "mm.mot", _grf_text(cols, header="units=mm\n")))[0]
    np.testing.assert_allclose(mm.cop, metres.cop * 1e-3)
    lines = _grf_text(cols).split("\n")
    lines[-4] = "\t".join(["9"] + lines[-4].split("\t")[1:])  # time jumps backwards later
    with pytest.raises(CaptureReadError, match="time does not increase"):
        read_grf_file(_write(tmp_path, "t.mot", "\n".join(lines)))
    with pytest.raises(CaptureReadError, match="no force set recognised"):
        read_grf_file(_write(tmp_path, "n.mot", _grf_text(["time", "a", "b"])))
    big = _grf_text(cols).split("\n")
    big[7:] = ["\t".join([r.split("\t")[0]] + [str(float(v) * 1000) for v in r.split("\t")[1:]])
               if r else r for r in big[7:]]
    with pytest.raises(CaptureReadError, match="millimetres"):
        read_grf_file(_write(tmp_path, "big.mot", "\n".join(big)))


def test_external_loads_faults(tmp_path, gait):
    xml = (gait / "subject01_walk1_grf.xml").read_text()
    mot = gait / "subject01_walk1_grf.mot"
    wrong = _write(tmp_path, "wrong.xml", xml.replace("1_ground_force_v", "2_ground_force_v"))
    with pytest.raises(CaptureReadError, match=r"wrong.xml.*'left'.*2_ground_force_vx"):
        read_grf_file(mot, wrong)
    body = _write(tmp_path, "body.xml", xml.replace(
        "<force_expressed_in_body> ground", "<force_expressed_in_body> calcn_r", 1))
    with pytest.raises(CaptureReadError, match="only forces expressed in ground"):
        read_grf_file(mot, body)
    broken = _write(tmp_path, "broken.xml", xml[:300])
    with pytest.raises(CaptureReadError, match="not valid XML"):
        read_grf_file(mot, broken)
    off = _write(tmp_path, "off.xml", xml.replace("<isDisabled> false", "<isDisabled> true", 1))
    (only,) = read_grf_file(mot, off)
    assert (only.name, only.foot) == ("left", "left")


def test_compiled_trc_parser_reads_what_the_row_reader_reads(shared_data):
    """The compiled block parser (the usual path) and the row-by-row reader (its
    fallback, with the error messages) give the same array on the real file and on the
    layouts writers produce: blank cells, trailing tabs, CR line ends, blank lines."""
    from gaitlab.io._decimals import parse_tabbed_with_blanks
    from gaitlab.io.trc_reader import _read_rows

    text = (shared_data / "opensim-gait2354" / "subject01_walk1.trc").read_text()
    lines = text.split("\n", 5)
    n_cols = 2 + 3 * int(lines[2].split("\t")[3])
    body = lines[5]
    rows = body.split("\n")
    blanked = [r if i % 7 else "\t".join(c if j % 5 else "" for j, c in
                                           enumerate(r.split("\t")))
               for i, r in enumerate(rows)]
    blanked = [r if not r or "\t" not in r or r.split("\t")[0] else "1" + r for r in blanked]
    variants = {
        "as written": body,
        "blank cells": "\n".join(blanked),
        "trailing tabs": "\n".join(r + "\t\t" if r.strip() else r for r in rows),
        "CR line ends": body.replace("\n", "\r\n"),
        "blank lines": body.replace("\n", "\n\n", 3),
    }
    for name, block in variants.items():
        fast = parse_tabbed_with_blanks(block, n_cols)
        assert fast is not None, name
        slow = _read_rows("t.trc", block.split("\n"), 5, n_cols, [f"c{i}" for i in range(n_cols)])
        np.testing.assert_array_equal(fast, slow, err_msg=name)
        assert np.isnan(fast).any() == (name == "blank cells"), name
    # what it does not take goes to the row reader (and its error messages)
    assert parse_tabbed_with_blanks(body.replace("\t", "\tx", 1), n_cols) is None
    assert parse_tabbed_with_blanks(body + "\n1\t2", n_cols) is None
