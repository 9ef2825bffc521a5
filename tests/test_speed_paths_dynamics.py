"""The compiled paths of capture to torques against the numpy code they replace and
their own Python source (``kernel.py_func``): the wrench reduction of the ground
reactions, the plate wrench before resampling, the plates' mean point and foot
distances, the zero-phase filters (dynamics and kinematics), the segment means of the
geometry, the batched segment derivatives and the skeleton's constant DH parts."""

from __future__ import annotations

import sys
import types
import warnings

import numpy as np
import pytest
from scipy import signal
from scipy.signal import sosfiltfilt

import gaitlab.dynamics._signal as S
import gaitlab.dynamics.lab_inverse_dynamics  # noqa: F401  (the module, not the function)
import gaitlab.kinematics.filtering as F
from gaitlab.dynamics.body_motion import FootContactPoints
from gaitlab.dynamics.wrench import GroundReaction, _reduce_wrench
from gaitlab.kinematics import _kernels
from gaitlab.kinematics import joint_angles as J
from gaitlab.model.skeleton import kk_constant

L = sys.modules["gaitlab.dynamics.lab_inverse_dynamics"]


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(
        np.signbit(np.nan_to_num(a)), np.signbit(np.nan_to_num(b)))


@pytest.mark.parametrize("seed", range(4))
def test_from_wrench_equals_numpy(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    for trial in range(50):
        n = int(rng.integers(1, 100))
        f = rng.normal(size=(n, 3)) * 300
        f[:, 2] = rng.normal(size=n) * 50 + 20
        m = rng.normal(size=(n, 3)) * 50
        if trial % 3 == 0:
            f[rng.integers(0, n)] = np.nan
            m[rng.integers(0, n), 1] = np.nan
        pt = rng.normal(size=3) if trial % 2 else rng.normal(size=(n, 3))
        z = 0.01 if trial % 4 else rng.normal(size=n)
        fb = None if trial % 5 else rng.normal(size=(n, 3))
        if fb is not None and n > 2:
            fb[1, 0] = np.nan
        want = GroundReaction._from_wrench_numpy("r", "s", f, m, pt, z, fb, 10.0)
        for kernel in (_reduce_wrench, _reduce_wrench.py_func):
            monkeypatch.setattr(sys.modules["gaitlab.dynamics.wrench"], "_reduce_wrench",
                                kernel)
            got = GroundReaction.from_wrench("r", "s", f, m, pt, z, fb, min_force_n=10.0)
            for k in ("force", "cop", "free_moment", "cop_defined"):
                assert _same(getattr(got, k), getattr(want, k)), (trial, k)


def test_plate_wrench_and_point_equal_numpy():
    rng = np.random.default_rng(11)
    for _ in range(60):
        n = int(rng.integers(1, 400))
        f = rng.normal(size=(n, 3)) * 300
        f[:, 2] = rng.normal(size=n) * 100 + 50
        cop, free = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
        for a in (f, cop, free):
            a[rng.integers(0, n, 3), rng.integers(0, 3, 3)] = np.nan
        free[rng.integers(0, n)] = np.inf
        pt = rng.normal(size=3)
        want, want_loaded = L._plate_wrench_numpy(f, cop, free, pt, 20.0)
        for kernel in (L._plate_wrench, L._plate_wrench.py_func):
            got, loaded = kernel(f, cop, free, pt, 20.0)
            assert _same(got, want) and np.array_equal(loaded, want_loaded)
        good = np.isfinite(cop).all(axis=1)
        for kernel in (L._finite_row_mean, L._finite_row_mean.py_func):
            mean, count = kernel(cop)
            assert count == good.sum()
            if count:
                assert _same(mean, np.nanmean(cop[good], axis=0))


def test_median_foot_distance_equals_numpy():
    rng = np.random.default_rng(12)
    for _ in range(60):
        n = int(rng.integers(2, 200))
        pts = {f"p{i}": rng.normal(size=(n, 3)) for i in range(int(rng.integers(1, 4)))}
        for p in pts.values():
            p[rng.random(n) < 0.1] = np.nan
        body = types.SimpleNamespace(feet={"right": FootContactPoints("right", "foot_r", pts)})
        s0 = int(rng.integers(0, n - 1))
        e0 = int(rng.integers(s0 + 1, n + 1))
        cop = rng.normal(size=(e0 - s0, 3))
        cop[rng.random(e0 - s0) < 0.1] = np.nan
        want = float(np.nanmedian(L._foot_distance(body, "right", cop, slice(s0, e0))))
        assert L._median_foot_distance(body, "right", cop, s0, e0) == want
        assert L._median_distance_kernel.py_func(tuple(pts.values()), cop, s0, e0) == want


def _side_numpy(force, moment, zsum):
    """The numpy code :func:`plates_to_feet` ran per foot before ``_side_wrench`` and
    ``_side_gaps``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(force[:, 2] > 0, zsum / force[:, 2], 0.0)
    z = np.nan_to_num(z)
    gr = GroundReaction.from_wrench("r", "s", np.nan_to_num(force), np.nan_to_num(moment),
                                    np.zeros(3), z)
    unknown = ~np.isfinite(force).all(axis=1)
    f = gr.force.copy()
    f[unknown] = np.nan
    unloaded = ~gr.cop_defined & ~unknown & (np.abs(f).sum(axis=1) == 0)
    cop = gr.cop.copy()
    cop[unloaded | unknown] = np.nan
    free = gr.free_moment.copy()
    free[unloaded] = 0.0
    return f, cop, free, gr.cop_defined


def test_plates_to_feet_side_kernels_equal_numpy():
    rng = np.random.default_rng(13)
    for trial in range(80):
        n = int(rng.integers(1, 300))
        force = rng.normal(size=(n, 3)) * 300
        force[:, 2] = rng.normal(size=n) * 300 + 100
        force[rng.random(n) < 0.3] = 0.0  # unloaded frames (the feet's swing)
        force[rng.random(n) < 0.1, 2] = -0.0
        moment = rng.normal(size=(n, 3)) * 50
        moment[force[:, 2] == 0] = 0.0
        zsum = rng.normal(size=n) * force[:, 2] * 0.01
        if trial % 2:
            force[rng.random(n) < 0.1] = np.nan  # frames no plate covers
            moment[np.isnan(force[:, 0])] = np.nan
            force[rng.integers(0, n), rng.integers(0, 3)] = np.inf
            zsum[rng.integers(0, n)] = np.nan
        want = _side_numpy(force, moment, zsum)
        for wrench, gaps in ((L._side_wrench, L._side_gaps),
                             (L._side_wrench.py_func, L._side_gaps.py_func)):
            fn, mn, z = wrench(force, moment, zsum)
            gr = GroundReaction.from_wrench("r", "s", fn, mn, np.zeros(3), z)
            got = (*gaps(force, gr.force, gr.cop, gr.free_moment, gr.cop_defined),
                   gr.cop_defined)
            for k, (a, b) in enumerate(zip(got, want, strict=True)):
                assert _same(a, b), (trial, k)


def test_add_stretch_equals_numpy():
    rng = np.random.default_rng(14)
    for trial in range(60):
        n = int(rng.integers(1, 300))
        f, m, p = (rng.normal(size=(n, 3)) * k for k in (300.0, 50.0, 1.0))
        if trial % 2:
            f[rng.random(n) < 0.1] = np.nan
        sums = (rng.normal(size=(n, 3)) * 100, rng.normal(size=(n, 3)) * 10,
                rng.normal(size=n))
        s0 = int(rng.integers(0, n))
        e0 = int(rng.integers(s0, n + 1))
        surface_z = float(rng.normal() * 0.01)
        want = [a.copy() for a in sums]  # what plates_to_feet did in numpy
        sl = slice(s0, e0)
        want[0][sl] += f[sl]
        want[1][sl] += m[sl] + np.cross(p[sl], f[sl])
        want[2][sl] += surface_z * f[sl, 2]
        for kernel in (L._add_stretch, L._add_stretch.py_func):
            got = [a.copy() for a in sums]
            kernel(*got, f, m, p, surface_z, s0, e0)
            for a, b in zip(got, want, strict=True):
                assert _same(a, b), trial


def test_filtfilt_columns_equals_scipy():
    rng = np.random.default_rng(13)
    for _ in range(30):
        n, k = int(rng.integers(31, 2000)), int(rng.integers(1, 8))
        x = np.cumsum(rng.normal(size=(n, k)), axis=0)
        sos = S.butterworth_sos(4, rng.uniform(0.02, 0.8))
        edge = min(n - 1, 72)
        want = sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=edge)
        assert _same(S._filtfilt_odd(sos, x, edge), want)
        for kernel in (S._filtfilt_columns, S._filtfilt_columns.py_func):
            assert _same(kernel(sos, S._zi_for(sos), np.ascontiguousarray(x), edge), want)
        x3 = rng.normal(size=(n, 2, 3))
        x3[5, 1, 2] = np.nan
        ref = x3.copy()
        bad = ~np.isfinite(ref)
        xf = S.fill_nan(ref)
        r = S._filtfilt_odd(S.butterworth_sos(4, 24 / 300), np.where(np.isfinite(xf), xf, 0.0),
                            min(n - 1, 72))
        r[bad] = np.nan
        assert _same(S.lowpass(x3, 600.0, 24.0), r)


def test_kinematic_sosfiltfilt_equals_scipy():
    rng = np.random.default_rng(14)
    for _ in range(30):
        n, k = int(rng.integers(2, 500)), int(rng.integers(1, 100))
        sos = F.butterworth_sos(int(rng.choice([2, 4, 6])), rng.uniform(0.01, 0.9))
        x = np.cumsum(rng.normal(size=(n, k)), axis=0)
        zi = F._sos_zi(sos.tobytes(), sos.shape[0]).reshape(sos.shape[0], 2, 1)
        y, _ = signal.sosfilt(sos, x, axis=0, zi=zi * x[0:1])
        y, _ = signal.sosfilt(sos, y[::-1], axis=0, zi=zi * y[-1:])
        want = y[::-1]
        assert _same(F._sosfiltfilt(sos, x), want)
        got = F._sosfiltfilt_columns.py_func(sos, F._sos_zi(sos.tobytes(), sos.shape[0]), x)
        assert _same(got, want)


def test_local_means_equal_numpy():
    rng = np.random.default_rng(15)
    for trial in range(40):
        n, k = int(rng.integers(1, 200)), int(rng.integers(1, 6))
        q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
        org = rng.normal(size=(n, 3))
        pts = [rng.normal(size=(n, 3)) for _ in range(k)]
        if trial % 3 == 0:
            pts[0][rng.random(n) < 0.3] = np.nan
        if trial % 7 == 0:
            pts[-1][:] = np.nan
        for kernel in (_kernels.local_means, _kernels.local_means.py_func):
            got = kernel(q, org, np.stack(pts))
            for i, p in enumerate(pts):
                v = np.einsum("nji,nj->ni", q, p - org)
                ok = np.isfinite(v).all(axis=1)
                want = v[ok].mean(axis=0) if ok.any() else np.full(3, np.nan)
                assert _same(got[i], want)
        assert all(_same(a, J._local_mean(q, org, p))
                   for a, p in zip(J._local_means(q, org, pts), pts, strict=True))


def test_segment_derivatives_batched_equal_one_segment_each(shared_data):
    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.jobs import run_job
    from gaitlab.kinematics import derivatives
    from gaitlab.kinematics.filtering import lowpass
    from gaitlab.kinematics.segment_derivatives import segment_derivatives

    f = shared_data / "opensim-gait2354"
    res = run_job(analyze(f / "subject01_walk1.trc",
                          AnalysisSettings(static=f / "subject01_static.trc", dynamics=False)))
    rots, origins = res.segment_rotation, res.segment_origin
    com, v, a, w, dw = segment_derivatives(res.body, rots, origins, res.rate_hz, 6.0)
    for sm in res.body.segments:
        c = origins[sm.name] + np.einsum("nij,j->ni", rots[sm.name], sm.com_local)
        vv, aa = derivatives.velocity_acceleration(c, res.rate_hz)
        ww = derivatives.angular_velocity_stacked(rots[sm.name][:, None], res.rate_hz)[:, 0]
        dd = derivatives.derivative(ww, res.rate_hz)
        both = lowpass(np.concatenate([aa, dd], axis=1), res.rate_hz, 6.0)[0]
        for got, want in ((com, c), (v, vv), (a, both[:, :3]), (w, ww), (dw, both[:, 3:])):
            assert got[sm.name].flags.c_contiguous
            np.testing.assert_array_equal(got[sm.name], want)


def test_constant_parts_equal_kk_constant(shared_data):
    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.jobs import run_job

    f = shared_data / "opensim-gait2354"
    res = run_job(analyze(f / "subject01_walk1.trc",
                          AnalysisSettings(static=f / "subject01_static.trc", dynamics=False)))
    skel = res.angles.skeleton
    for frame, (r0, p0) in zip(skel.frames, skel._constant_parts, strict=True):
        r, p = kk_constant(frame.gamma, frame.b, frame.alpha, frame.d, frame.theta, frame.r)
        np.testing.assert_array_equal(r0, r)
        np.testing.assert_array_equal(p0, p)


def test_unload_cop_equals_numpy():
    from gaitlab.io import mot_reader

    rng = np.random.default_rng(16)
    for trial in range(60):
        n = int(rng.integers(1, 500))
        force = rng.normal(size=(n, 3)) * 30
        force[rng.random((n, 3)) < 0.05] = np.nan
        cop = rng.normal(size=(n, 3)) * (30 if trial % 5 == 0 else 1)
        cop[rng.random((n, 3)) < 0.1] = np.nan
        want = cop.copy()
        unloaded = ~(np.linalg.norm(force, axis=1) >= 20.0)
        want[unloaded] = np.nan
        loaded = want[~unloaded]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            far = np.nanmax(np.abs(loaded)) if loaded.size else np.nan
        for kernel in (mot_reader._unload_cop, mot_reader._unload_cop.py_func):
            got = cop.copy()
            g = kernel(force, got, 20.0)
            assert _same(got, want)
            assert (np.isnan(g) and np.isnan(far)) or g == far


def test_interp_columns_equals_numpy():
    rng = np.random.default_rng(17)
    for trial in range(60):
        m, k = int(rng.integers(2, 2000)), int(rng.integers(1, 8))
        xp = np.cumsum(rng.uniform(0.001, 0.01, m)) + rng.normal()
        fp = rng.normal(size=(m, k)) * 100
        if trial % 3 == 0:
            fp[rng.integers(0, m)] = np.inf
            fp[rng.integers(0, m), 0] = np.nan
        x = rng.uniform(xp[0] - 0.05, xp[-1] + 0.05, int(rng.integers(1, 200)))
        x[: min(3, x.size)] = xp[rng.integers(0, m, min(3, x.size))]  # on the samples
        if trial % 4 == 0:
            x[-1] = np.nan
        want = np.stack([np.interp(x, xp, fp[:, c]) for c in range(k)], axis=1)
        for kernel in (S._interp_columns, S._interp_columns.py_func):
            assert _same(kernel(x, xp, fp), want), trial
    t = 0.4 + np.arange(73) / 60
    v = rng.normal(size=(1501, 6))
    got = S.resample(v, 600.0, 0.0, t, 24.0)
    lp = S.lowpass(v, 600.0, 24.0)
    want = np.stack([np.interp(np.clip(t, 0, 1500 / 600), np.arange(1501) / 600, lp[:, c])
                     for c in range(6)], axis=1)
    assert _same(got, want)


def test_skeleton_dict_rounds_as_one_call_per_joint(shared_data):
    import json

    from gaitlab.analysis.analyze import AnalysisSettings, analyze
    from gaitlab.jobs import run_job

    f = shared_data / "opensim-gait2354"
    res = run_job(analyze(f / "subject01_walk1.trc",
                          AnalysisSettings(static=f / "subject01_static.trc", dynamics=False)))
    skel = res.angles.skeleton
    got = skel.to_dict()["joints"]
    want = [(np.round(j.offset, 6).tolist(), np.round(j.rest, 6).tolist())
            for j in skel.joints]
    assert json.dumps([(g["offset_m"], g["rest_rotation"]) for g in got]) == json.dumps(want)


def test_median_of_finite_and_finite_rows_equal_numpy():
    rng = np.random.default_rng(11)
    for t in range(3000):
        n = int(rng.integers(1, 80))
        a = rng.normal(size=n)
        if t % 3 == 0:
            a[rng.random(n) < 0.5] = 0.0
        if t % 3 == 1:
            a[rng.random(n) < 0.5] = -0.0
        if t % 5 == 0:
            a = np.round(a, 1)
        want = float(np.median(a))
        got = S.median_of_finite(a)
        assert got == want and np.signbit(got) == np.signbit(want)
        x = rng.normal(size=(n, 3))
        x[rng.random((n, 3)) < 0.1] = np.nan
        x[rng.random((n, 3)) < 0.05] = np.inf
        np.testing.assert_array_equal(S.finite_rows(x), np.isfinite(x).all(axis=1))
