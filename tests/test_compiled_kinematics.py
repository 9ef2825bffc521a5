"""The compiled per-frame solvers (numba) against straightforward references, real data.

* the rigid fits of the marker clusters (gaitlab.model._fit_kernels: Horn's quaternion
  with QCP's Newton iteration) against the textbook SVD solution (Kabsch), frame by frame,
  with markers hidden in some frames;
* the whole reconstruction (articular centres with static calibration, segment frames,
  joint variables, OpenSim angles) compiled against the same source run as plain Python
  (``NUMBA_DISABLE_JIT=1``, in a child process): a speed-up that changes what the
  kernels compute, or how numba compiles them, shows here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gaitlab.io import read_capture
from gaitlab.kinematics.gaps import fill_gaps
from gaitlab.kinematics.joint_angles import reconstruct
from gaitlab.model.joint_centres import compute_centres, rigid_fit_many
from gaitlab.model.markersets import choose_markerset

WINDOW = (0.4, 1.6)  # s: OpenSim's example frames, 73 frames (the benchmark's)
SHORT = (0.4, 0.9)  # s, 31 frames: plain Python runs the kernels ~1000 times slower


def _calibrated(folder: Path, window: tuple[float, float] | None = WINDOW):
    walk = read_capture(folder / "subject01_walk1.trc").canonical_markers()
    static = read_capture(folder / "subject01_static.trc").canonical_markers()
    ms = choose_markerset(walk.labels, static.labels).markerset
    static, _ = fill_gaps(static, 0.1, tuple(set(ms.bind(static.labels).values())))
    static_cs = compute_centres(ms, static, static=True)
    if window is not None:
        from dataclasses import replace

        t = walk.time
        sel = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
        walk = replace(walk, positions=walk.positions[sel].copy())
    return ms, walk, static_cs


def _kabsch(local: np.ndarray, observed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the rotation and translation minimising sum |R a + t - b|^2 over the
    markers seen (SVD of the cross-covariance), NaN with fewer than three."""
    n = observed.shape[0]
    r = np.full((n, 3, 3), np.nan)
    t = np.full((n, 3), np.nan)
    for k in range(n):
        seen = np.isfinite(observed[k]).all(axis=1)
        if seen.sum() < 3:
            continue
        a, b = local[seen], observed[k, seen]
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
        d = np.sign(np.linalg.det(vt.T @ u.T))
        r[k] = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
        t[k] = cb - r[k] @ ca
    return r, t


def test_rigid_fits_match_the_svd_solution(shared_data: Path):
    ms, walk, static_cs = _calibrated(shared_data / "opensim-gait2354", window=None)
    pairs = []
    for seg, (names, local, _) in static_cs.clusters.items():
        obs = np.stack([walk.positions[:, walk.index(ms.bind(walk.labels)[c])] for c in names],
                       axis=1)
        # hide markers in some frames: one of them every 5th frame, all but two every 17th
        obs = obs.copy()
        obs[::5, 0] = np.nan
        obs[3::17, 2:] = np.nan
        pairs.append((seg, local, obs))
    assert len(pairs) >= 4
    fits = rigid_fit_many([(loc, obs) for _, loc, obs in pairs])
    for (seg, loc, obs), (r, t) in zip(pairs, fits, strict=True):
        r_ref, t_ref = _kabsch(loc, obs)
        np.testing.assert_array_equal(np.isnan(r[:, 0, 0]), np.isnan(r_ref[:, 0, 0]))
        ok = np.isfinite(r_ref[:, 0, 0])
        assert ok.sum() > 100, seg
        np.testing.assert_allclose(r[ok], r_ref[ok], rtol=0, atol=1e-9, err_msg=seg)
        np.testing.assert_allclose(t[ok], t_ref[ok], rtol=0, atol=1e-9, err_msg=seg)


# The child: the same reconstruction with numba's compiler off (the kernels' Python source).
_CHILD = r"""
import json, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, sys.argv[1])
import test_compiled_kinematics as T
from gaitlab.kinematics.joint_angles import reconstruct
from gaitlab.model.joint_centres import compute_centres
ms, walk, static_cs = T._calibrated(Path(sys.argv[2]), T.SHORT)
cs = compute_centres(ms, walk, reference=static_cs)
out = {}
for dof in (38, 26):
    ja = reconstruct(cs, dof, static=static_cs)
    out.update(T._outputs(dof, cs, ja))
np.savez(sys.argv[3], **out)
print(json.dumps({"arrays": len(out)}))
"""


def _outputs(dof, cs, ja) -> dict[str, np.ndarray]:
    out = {f"centre.{k}": v for k, v in cs.centres.items()}
    out.update({f"landmark.{k}": v for k, v in cs.landmarks.items()})
    out[f"{dof}.q"] = ja.q
    out.update({f"{dof}.rot.{k}": v for k, v in ja.frames.rotation.items()})
    out.update({f"{dof}.coord.{k}": v for k, v in ja.coordinates.items()})
    out.update({f"{dof}.error.{k}": v for k, v in ja.error_m.items()})
    return out


def test_compiled_reconstruction_equals_its_python_source(shared_data: Path, tmp_path: Path):
    folder = shared_data / "opensim-gait2354"
    ms, walk, static_cs = _calibrated(folder, SHORT)
    cs = compute_centres(ms, walk, reference=static_cs)
    ours: dict[str, np.ndarray] = {}
    for dof in (38, 26):
        ours.update(_outputs(dof, cs, reconstruct(cs, dof, static=static_cs)))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(Path(__file__).parent), str(folder),
         str(tmp_path / "python.npz")], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1])["arrays"] == len(ours)
    ref = np.load(tmp_path / "python.npz")
    assert set(ref.files) == set(ours)
    checked = 0
    for key, value in ours.items():
        expected = ref[key]
        np.testing.assert_array_equal(np.isnan(value), np.isnan(expected), err_msg=key)
        ok = np.isfinite(expected)
        scale = max(float(np.abs(expected[ok]).max()), 1e-12) if ok.any() else 1.0
        np.testing.assert_allclose(value[ok], expected[ok], rtol=0, atol=1e-12 * scale,
                                   err_msg=key)
        checked += int(ok.sum())
    assert checked > 15_000


@pytest.mark.parametrize("dof", [38, 26])
def test_segment_axes_follow_the_limbs(shared_data: Path, dof: int):
    # the compiled solver's segment y axes point from the distal to the proximal centre
    # (below a spherical joint; a pin's child follows only in the pin's plane)
    ms, walk, static_cs = _calibrated(shared_data / "opensim-gait2354")
    cs = compute_centres(ms, walk, reference=static_cs)
    frames = reconstruct(cs, dof, static=static_cs).frames
    limbs = [("thigh_r", "hip_r", "knee_r"), ("upper_arm_l", "shoulder_l", "elbow_l")]
    if dof == 38:
        limbs += [("shank_l", "knee_l", "ankle_l"), ("forearm_r", "elbow_r", "wrist_r")]
    for seg, prox, dist in limbs:
        v = cs.centres[prox] - cs.centres[dist]
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        np.testing.assert_allclose(frames.rotation[seg][:, :, 1], v, atol=1e-12, err_msg=seg)
        r = frames.rotation[seg]
        np.testing.assert_allclose(r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape),
                                   atol=1e-12)


def test_distances_are_numpys_norm():
    from gaitlab.kinematics import _kernels as K

    rng = np.random.default_rng(5)
    for n in (0, 1, 7, 73, 5000):
        a = rng.normal(size=(n, 3)) * rng.uniform(1e-3, 1e3, size=(n, 1))
        b = rng.normal(size=(n, 3))
        if n > 4:
            a[1, 0] = np.nan
            b[2, 2] = np.inf
            a[3] = b[3]
            a[4, 1] = -0.0
        want = np.linalg.norm(a - b, axis=1)
        for fn in (K.distances, K.distances.py_func):
            got = fn(a, b)
            assert np.array_equal(got, want, equal_nan=True)
        assert np.array_equal(K.distances(a[::-1], b[::-1]),
                              np.linalg.norm(a[::-1] - b[::-1], axis=1), equal_nan=True)


def test_derivative_is_numpys_gradient():
    from gaitlab.kinematics.derivatives import derivative

    rng = np.random.default_rng(9)
    for shape in ((2,), (3, 3), (73, 3), (73, 3, 3), (151, 4, 3, 3)):
        x = rng.normal(size=shape) * 10 ** rng.uniform(-3, 3)
        x.flat[rng.integers(x.size)] = np.nan
        for rate in (100.0, 60.0, 120.0, 1000.0 / 3.0, np.float64(600.0)):
            for a in (x, x[::-1], np.asfortranarray(x)):
                want = np.gradient(a, 1.0 / rate, axis=0)
                got = derivative(a, rate)
                assert got.shape == want.shape and got.dtype == want.dtype
                assert np.array_equal(got, want, equal_nan=True)
    assert np.isnan(derivative(np.zeros((1, 3)), 100.0)).all()
