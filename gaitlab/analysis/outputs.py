"""The dynamics' result files: support phases, estimated GRF, generalized forces.

* ``support.csv`` -- ``time_s,right_contact,left_contact,phase`` (1/0 contacts; phase
  ``double``, ``single_right``, ``single_left`` or ``none``);
* ``grf_estimated.mot`` -- OpenSim external-loads table: per foot (``_r``, ``_l``) the
  force ``ground_force_<s>_v{x,y,z}`` (N, on the body), its point of application
  ``ground_force_<s>_p{x,y,z}`` (the centre of pressure, m) and the torque about that
  point ``ground_torque_<s>_{x,y,z}`` (N·m), in the input's own lab axes; a foot off the
  ground has zero force and torque (its point is held at the last one);
  ``grf_estimated.xml`` -- the OpenSim ExternalLoads that applies it to calcn_r/calcn_l;
* ``inverse_dynamics.sto`` / ``inverse_dynamics_measured.sto`` -- generalized forces as
  OpenSim's InverseDynamicsTool writes them (``<coordinate>_moment`` N·m,
  ``pelvis_t{x,y,z}_force`` N), from the estimated and from the measured reactions.

Every file is written atomically; rows are the frames ``joint_angles.mot`` holds.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from gaitlab.capture.model import LabFrame
from gaitlab.dynamics import GroundReaction, SupportPhases
from gaitlab.io.opensim_writer import atomic_write_text, write_motion

__all__ = [
    "support_csv",
    "grf_columns",
    "write_grf_mot",
    "external_loads_xml",
    "write_generalized",
    "write_text",
    "write_bytes",
]

_SUFFIX = {"right": "r", "left": "l"}


def support_csv(time: np.ndarray, support: SupportPhases, keep: np.ndarray) -> str:
    """The text of ``support.csv`` for the kept frames."""
    idx = np.flatnonzero(keep)
    r = support.contact["right"].astype(int)[idx].tolist()  # Python scalars: no numpy
    left = support.contact["left"].astype(int)[idx].tolist()  # scalar per value
    t = np.asarray(time, dtype=float)[idx].tolist()
    ph = np.asarray(support.phase)[idx].tolist()
    lines = ["time_s,right_contact,left_contact,phase"]
    lines += [f"{a:.6f},{b},{c},{d}" for a, b, c, d in zip(t, r, left, ph, strict=True)]
    return "\n".join(lines) + "\n"


def _hold(points: np.ndarray) -> np.ndarray:
    """Undefined points take the previous defined one (else the next, else zero)."""
    p = np.array(points, dtype=float)
    ok = np.isfinite(p).all(axis=1)
    if not ok.any():
        return np.zeros_like(p)
    idx = np.where(ok, np.arange(len(p)), -1)
    last = np.maximum.accumulate(idx)
    first = int(np.argmax(ok))
    src = np.where(last >= 0, last, first)
    return p[src]


def grf_columns(feet: Mapping[str, GroundReaction], lab: LabFrame) -> dict[str, np.ndarray]:
    """OpenSim external-loads columns of both feet, in the file's own lab axes."""
    cols: dict[str, np.ndarray] = {}
    for side in ("right", "left"):
        s = _SUFFIX[side]
        gr = feet[side]
        f = np.nan_to_num(gr.force)
        loaded = np.abs(f).sum(axis=1) > 0
        point = np.where(loaded[:, None], gr.cop, np.nan)
        point = _hold(point)
        torque = np.where(loaded[:, None], np.nan_to_num(gr.free_moment), 0.0)
        for name, vec in (("ground_force_%s_v", f), ("ground_force_%s_p", point),
                          ("ground_torque_%s_", torque)):
            orig = lab.to_original(vec)
            for k, axis in enumerate("xyz"):
                cols[(name % s) + axis] = orig[:, k]
    return cols


def write_grf_mot(path: str | Path, time: np.ndarray, feet: Mapping[str, GroundReaction],
                  lab: LabFrame, keep: np.ndarray, comments: Sequence[str] = ()) -> Path:
    cols = {k: v[keep] for k, v in grf_columns(feet, lab).items()}
    return write_motion(path, time[keep], cols, name="grf_estimated", in_degrees=False,
                        comments=list(comments))


def external_loads_xml(datafile: str) -> str:
    """An OpenSim ExternalLoads file applying ``grf_estimated.mot`` to the two calcanei."""
    forces = []
    for side, s in (("right", "r"), ("left", "l")):
        forces.append(f"""			<ExternalForce name="{side}">
				<applied_to_body>calcn_{s}</applied_to_body>
				<force_expressed_in_body>ground</force_expressed_in_body>
				<point_expressed_in_body>ground</point_expressed_in_body>
				<force_identifier>ground_force_{s}_v</force_identifier>
				<point_identifier>ground_force_{s}_p</point_identifier>
				<torque_identifier>ground_torque_{s}_</torque_identifier>
				<data_source_name>{datafile}</data_source_name>
			</ExternalForce>""")
    body = "\n".join(forces)
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<OpenSimDocument Version="40000">
	<ExternalLoads name="gaitlab_estimated">
		<objects>
{body}
		</objects>
		<groups />
		<datafile>{datafile}</datafile>
	</ExternalLoads>
</OpenSimDocument>
"""


def write_generalized(path: str | Path, time: np.ndarray, columns: Mapping[str, np.ndarray],
                      order: Sequence[str], keep: np.ndarray, comments: Sequence[str] = ()
                      ) -> tuple[Path, list[str]]:
    """Write generalized forces (OpenSim's InverseDynamicsTool layout) for kept frames.

    A column undefined in some kept frames (a riding arm, a gap) is interpolated there
    and said in the returned notes; undefined throughout, it is written as zero.
    """
    notes: list[str] = []
    n = len(time)
    idx = np.arange(n)
    names = [name for name in order if name in columns]
    # the columns as the rows of one block: one finiteness check and one selection of
    # the kept frames for all (~40 columns), the undefined ones mended row by row
    values = [np.asarray(columns[name], float) for name in names]
    if all(v.shape == (n,) for v in values):
        block = np.array(values).reshape(len(names), n)
        finite = np.isfinite(block)
        mend = np.flatnonzero((keep & ~finite).any(axis=1)) if names else []
    else:  # odd shapes: column by column (format_motion says what is wrong)
        block, finite, mend = None, None, range(len(names))
    rows: dict[int, np.ndarray] = {}
    for i in mend:
        name = names[i]
        v = values[i].copy() if block is None else block[i]
        fin = np.isfinite(v) if block is None else finite[i]
        bad = keep & ~fin
        if bad.any():
            ok = keep & fin
            if ok.any():
                v[bad] = np.interp(idx[bad], idx[ok], v[ok])
                notes.append(f"{Path(path).name}: {name} interpolated over {int(bad.sum())} "
                             "frames where it is undefined")
            else:
                v[:] = 0.0
                notes.append(f"{Path(path).name}: {name} undefined throughout, written as 0")
        rows[i] = v[keep]
    kept = block[:, keep] if block is not None else None
    out: dict[str, np.ndarray] = {
        name: rows[i] if i in rows else kept[i] for i, name in enumerate(names)}
    p = write_motion(path, time[keep], out, name="Inverse Dynamics Generalized Forces",
                     in_degrees=False, comments=list(comments))
    return p, notes


def write_text(path: str | Path, text: str) -> Path:
    atomic_write_text(path, text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` so that the file appears complete or not at all."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path
