"""The compiled reductions of the lab-axes detection (gaitlab/capture/_lab_kernels.py)
against the numpy calls they replace and against their own Python source
(``kernel.py_func``), on random data with gaps, zeros and infinities, and the whole
detection on real captures with every kernel swapped for its source."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

from gaitlab.capture import _lab_kernels as K
from gaitlab.capture import lab_frame as LF
from gaitlab.capture.model import LabFrame
from gaitlab.io import read_capture


def _positions(rng, n, k, gaps=0.1):
    p = rng.normal(size=(n, k, 3)) * rng.uniform(0.01, 2.0)
    p[rng.random((n, k)) < gaps] = np.nan
    return p


def _same(a, b):
    return np.array_equal(a, b, equal_nan=True) and np.array_equal(
        np.signbit(np.nan_to_num(a)), np.signbit(np.nan_to_num(b)))


@pytest.fixture
def quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


@pytest.mark.parametrize("seed", range(6))
def test_reductions_equal_numpy(seed, quiet):
    rng = np.random.default_rng(seed)
    for trial in range(12):
        n, k = int(rng.integers(2, 300)), int(rng.integers(1, 20))
        p = _positions(rng, n, k)
        if trial % 4 == 0:
            p[:, 0, :] = np.nan  # a marker never seen
        if trial % 5 == 0:
            p[:3] = 0.0
            p[4, -1, 2] = -0.0
        idx = np.array(sorted(rng.choice(k, int(rng.integers(1, k + 1)), replace=False)),
                       dtype=np.int64)
        ref = np.nanmean(p[:, idx, :], axis=1)
        for f in (K.group_mean, K.group_mean.py_func):
            assert _same(f(p, idx), ref)
        ref = np.nanmax(np.nan_to_num(np.nanstd(p, axis=0), nan=0.0), axis=1)
        for f in (K.marker_std_max, K.marker_std_max.py_func):
            assert _same(f(p), ref)
        for axis in (0, 1):
            assert _same(LF._nanmedian(p, axis), np.nanmedian(p, axis=axis))
            lanes = np.sort(np.moveaxis(p, axis, -1), axis=-1).reshape(-1, p.shape[axis])
            assert _same(K.median_lanes(lanes), K.median_lanes.py_func(lanes))
        a = p[:, :, 0]
        srt = np.sort(a, axis=0)
        for q in (2, 5, 10, 50, 95, 98):
            assert _same(LF._nanpercentile(a, q), np.nanpercentile(a, q, axis=0))
            o1, c1 = K.percentile_columns(srt, float(q))
            o2, c2 = K.percentile_columns.py_func(srt, float(q))
            assert _same(o1, o2) and np.array_equal(c1, c2)


@pytest.mark.parametrize("seed", range(4))
def test_gaps_swing_spread_equal_numpy(seed, quiet):
    rng = np.random.default_rng(100 + seed)
    for _trial in range(12):
        n, k = int(rng.integers(1, 300)), int(rng.integers(1, 20))
        p = _positions(rng, n, k)
        p[rng.random((n, k, 3)) < 0.02] = np.inf
        p[rng.random((n, k)) < 0.05] = 0.0
        ref = p.copy()
        ref[np.all(ref == 0.0, axis=2)] = np.nan
        ref[~np.all(np.isfinite(ref), axis=2)] = np.nan
        for f in (K.mark_gaps, K.mark_gaps.py_func):
            got = p.copy()
            f(got)
            assert _same(got, ref)
        p = ref
        for window in (3, 5, 120, max(3, n)):
            want = np.nan_to_num(np.sqrt(np.nanmean((p - LF._moving_mean(p, window)) ** 2,
                                                    axis=0)))
            for f in (K.swing, K.swing.py_func):
                assert _same(f(p, window), want)
        use = rng.random(k) < 0.7
        if use.any():
            u = p[:, use, :]
            want = np.nanmax(u, axis=1) - np.nanmin(u, axis=1)
            for f in (K.spread, K.spread.py_func):
                assert _same(f(p, use), want)


def test_loaded_sum_equals_numpy():
    rng = np.random.default_rng(7)
    for _ in range(30):
        n = int(rng.integers(1, 2000))
        f = rng.normal(size=(n, 3)) * 100
        f[rng.random((n, 3)) < 0.05] = np.nan
        f[rng.random((n, 3)) < 0.01] = np.inf
        loaded = (np.linalg.norm(f, axis=1) > 20.0) & np.all(np.isfinite(f), axis=1)
        for fn in (K.loaded_sum, K.loaded_sum.py_func):
            s, seen = fn(f, 20.0)
            assert seen == loaded.any()
            if seen:
                assert np.array_equal(s, f[loaded].sum(axis=0))


CAPTURES = [
    ("opensim-gait2354/subject01_walk1.trc", "opensim-gait2354/subject01_walk1_grf.mot",
     "opensim-gait2354/subject01_walk1_grf.xml"),
    ("opensim-gait2354/subject01_static.trc", None, None),
    ("c3d-org/gait-raw.c3d", None, None),
    ("c3d-org/Eb015pi.c3d", None, None),
]


@pytest.mark.parametrize("files", CAPTURES, ids=lambda f: f[0].split("/")[-1])
def test_detection_with_python_kernels_is_the_same(shared_data, monkeypatch, files):
    path, grf, xml = (None if f is None else shared_data / f for f in files)
    if not path.exists():
        pytest.skip(f"{path} not available")
    cap = read_capture(path, grf=grf, external_loads=xml)
    compiled = _fields(LF.detect_lab_frame(cap))
    assert compiled == _fields(cap.lab_frame)
    swapped = 0
    for name, obj in list(vars(K).items()):
        if isinstance(obj, CPUDispatcher):
            monkeypatch.setattr(K, name, obj.py_func)
            swapped += 1
    assert swapped >= 11
    assert _fields(LF.detect_lab_frame(cap)) == compiled


def _fields(lab):
    return (lab.vertical_axis, lab.progression_axis, lab.treadmill, lab.belt_speed_m_s,
            lab.method, lab.rotation.tobytes())



@pytest.mark.parametrize("seed", range(4))
def test_medians_means_and_fractions_equal_numpy(seed, quiet):
    """The median along any axis, the median of a whole array, ``nan_to_num``, the
    column ``nanmean`` and the finite fraction (``_lab_kernels``' later kernels) against
    numpy and against their own source."""
    rng = np.random.default_rng(200 + seed)
    for trial in range(12):
        n, k = int(rng.integers(1, 120)), int(rng.integers(1, 20))
        p = _positions(rng, n, k)
        if trial % 3 == 0:
            p[:, 0, :] = np.nan
        if trial % 4 == 0:
            p[:2] = -0.0
            p[3:5, :, 1] = np.inf
        for axis in (0, 1, 2, -1):
            want = np.nanmedian(p, axis=axis)
            assert _same(LF._nanmedian(p, axis), want)
            s = np.sort(np.moveaxis(p, axis, 1), axis=1)
            assert _same(K.median_middle(s), K.median_middle.py_func(s))
            assert _same(K.median_middle(s), np.nanmedian(s, axis=1))
        for a in (p[..., 0], p[:, 0, 2], p[:, :, 1].ravel()):
            if np.isfinite(a).any():
                assert _same(LF._median_of(a), np.nanmedian(a))
            fin = a[~np.isnan(a)]
            if fin.size:
                assert _same(LF._median_of(fin), np.median(fin))
        flat = p.ravel()
        for f in (K.nan_to_num, K.nan_to_num.py_func):
            assert _same(f(flat), np.nan_to_num(flat))
        a = p[:, :, 0]
        for f in (K.column_nanmean, K.column_nanmean.py_func):
            assert _same(f(np.ascontiguousarray(a)), np.nanmean(a, axis=0))
        for f in (K.finite_fraction, K.finite_fraction.py_func):
            assert _same(f(p[..., 0]), np.mean(np.isfinite(p[..., 0]), axis=0))


@pytest.mark.parametrize("seed", range(3))
def test_median_group_offset_equals_numpy(seed, quiet):
    rng = np.random.default_rng(300 + seed)
    for trial in range(15):
        n, k = int(rng.integers(1, 150)), int(rng.integers(2, 15))
        p = _positions(rng, n, k, gaps=0.3 if trial % 2 else 0.05)
        if trial % 4 == 0:
            p[:, 0, :] = np.nan
        if trial % 5 == 0:
            p[: n // 2] = 0.0
        ia = np.array(sorted(rng.choice(k, int(rng.integers(1, k)), replace=False)),
                      dtype=np.int64)
        ib = np.array(sorted(rng.choice(k, int(rng.integers(1, k)), replace=False)),
                      dtype=np.int64)
        want = np.nanmedian(np.nanmean(p[:, ia, :], axis=1) - np.nanmean(p[:, ib, :], axis=1),
                            axis=0)
        for f in (K.median_group_offset, K.median_group_offset.py_func):
            assert _same(f(p, ia, ib), want)
        assert _same(LF._median_group_offset(p, list(ia), list(ib)), want)


def _walk(rng, n, k):
    """Smooth marker paths (m): velocities of a few decimetres a second at 60 Hz."""
    p = np.cumsum(rng.normal(size=(n, k, 3)) * 0.003, axis=0) + rng.normal(size=(1, k, 3))
    p[rng.random((n, k)) < rng.uniform(0, 0.4)] = np.nan
    return p


class _Stub:
    """The few ``_Motion`` attributes the path and belt-speed cues read."""

    def __init__(self, pos, body, dt):
        self.pos, self.body, self.dt, self.n_frames = pos, body, dt, pos.shape[0]

    relative = LF._Motion.relative
    lab_velocity = LF._Motion.lab_velocity


def _relative_path_numpy(m, idx, horiz, k):
    rel = m.relative(idx)[::k][..., horiz]
    if rel.shape[0] < 2:
        return 0.0
    step = np.linalg.norm(np.diff(rel, axis=0), axis=2)
    # (the mean by column_nanmean, the median by _median_of, as the method took them
    # before its kernel: they are compared with numpy above)
    per_marker = np.where(np.isfinite(step).any(axis=0), K.column_nanmean(step), np.nan)
    path = per_marker * step.shape[0]
    return LF._median_of(path) if np.isfinite(path).any() else 0.0


def _belt_speed_numpy(m, feet, up, forward):
    vel = m.lab_velocity(feet)
    h = m.pos[:-1, feet, :] @ up
    lo, hi = np.nanpercentile(h, (5, 95), axis=0)
    stance = (h <= lo + 0.25 * (hi - lo)) & (np.abs(vel @ up) < 0.25)
    v = (vel @ forward)[stance]
    v = v[np.isfinite(v)]
    return -float(np.median(v)) if v.size >= 5 else None


@pytest.mark.parametrize("seed", range(3))
def test_path_and_belt_kernels_equal_numpy(seed, quiet):
    """The feet's path relative to the body and the stance feet's speed (compiled)
    against the numpy steps they replace, and each kernel against its source."""
    rng = np.random.default_rng(300 + seed)
    believed = 0
    for trial in range(60):
        n, k = int(rng.integers(3, 90)), int(rng.integers(1, 12))
        m = _Stub(_walk(rng, n, k), rng.normal(size=(n, 3)) * 0.01, 1 / 60)
        if trial % 5 == 0:
            m.pos[:, 0] = np.nan
        idx = rng.choice(k, size=int(rng.integers(1, k + 1)), replace=False)
        a, b = rng.choice(3, 2, replace=False)
        up, fwd = np.zeros(3), np.zeros(3)
        up[a], fwd[b] = rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0])
        horiz = [i for i in range(3) if i != a]
        # the method (every 6th frame at 60 Hz), then the kernel at other strides
        assert _same(LF._Motion.relative_path(m, idx, horiz),
                     _relative_path_numpy(m, idx, horiz, 6))
        stride = int(rng.integers(1, 8))
        want = _relative_path_numpy(m, idx, horiz, stride)
        ii = idx.astype(np.int64)
        for f in (K.relative_path, K.relative_path.py_func):
            r = f(m.pos, ii, m.body, stride, horiz[0], horiz[1])
            assert _same(0.0 if r == -1.0 else r, want)
        want_b = _belt_speed_numpy(m, idx, up, fwd)
        got_b = LF._belt_speed(m, idx, up, fwd)
        assert (want_b is None and got_b is None) or _same(got_b, want_b)
        believed += want_b is not None
        h = K.feet_heights(m.pos, ii, up)
        assert _same(h, K.feet_heights.py_func(m.pos, ii, up))
        lo, hi = LF._nanpercentiles(h, (5, 95))
        assert _same(np.array(K.stance_speed(m.pos, ii, m.dt, up, fwd, h, lo, hi)),
                     np.array(K.stance_speed.py_func(m.pos, ii, m.dt, up, fwd, h, lo, hi)))
    assert believed >= 10  # the stance cue was met, not only refused


def test_correlation_and_axes_equal_numpy(quiet):
    """The geometric cue's correlation and the lab frame's left axis against
    ``np.corrcoef`` and ``np.cross``."""
    rng = np.random.default_rng(7)
    for n in range(2, 120):
        x, y = rng.normal(size=n), rng.normal(size=n) * rng.uniform(0.01, 10)
        if n % 7 == 0:
            y = 2 * x + 1
        if n % 11 == 0:
            y = np.full(n, 0.3)  # no deviation: numpy's NaN
        assert _same(np.float64(LF._correlation(x, y)), np.corrcoef(x, y)[0, 1])
    for a in "XYZ":
        for b in "XYZ".replace(a, ""):
            for sa in "+-":
                for sb in "+-":
                    up = np.zeros(3)
                    up["XYZ".index(a)] = 1.0 if sa == "+" else -1.0
                    fwd = np.zeros(3)
                    fwd["XYZ".index(b)] = 1.0 if sb == "+" else -1.0
                    want = np.vstack([fwd, np.cross(up, fwd), up])
                    got = LabFrame.from_axes(sa + a, sb + b).rotation
                    assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("seed", range(3))
def test_body_path_and_heights_equal_numpy(seed, quiet):
    """The body's velocity and displacement (compiled) and the markers' median heights
    along one axis against the numpy steps they replace, and against their source."""
    rng = np.random.default_rng(400 + seed)
    for trial in range(20):
        n, k = int(rng.integers(2, 90)), int(rng.integers(1, 25))
        pos = _walk(rng, n, k)
        if trial % 4 == 0:
            pos[:, : k // 2 + 1] = np.nan  # frames where no marker is seen
        dt = 1 / 60
        idx = np.sort(rng.choice(k, size=int(rng.integers(1, k + 1)), replace=False))
        vel = np.diff(pos[:, idx, :], axis=0) / dt
        for f in (K.marker_velocity, K.marker_velocity.py_func):
            assert _same(f(pos, idx.astype(np.int64), dt), vel)
        body_vel = np.nan_to_num(np.nanmedian(vel, axis=1))
        body = np.vstack([np.zeros((1, 3)), np.cumsum(body_vel * dt, axis=0)])
        for f in (K.body_path, K.body_path.py_func):
            got_v, got_b = f(np.sort(vel, axis=1), dt)
            assert _same(got_v, body_vel) and _same(got_b, body)
        body_vel = rng.normal(size=(max(n - 1, 0), 3))
        for axis in range(3):
            want = (vel - body_vel[:, None, :])[..., axis]
            for f in (K.relative_velocity_along, K.relative_velocity_along.py_func):
                assert _same(f(pos, idx.astype(np.int64), dt, body_vel, axis), want)
        m = LF._Motion(pos, 60.0)
        if m.use.any():
            for axis in range(3):
                assert _same(m.heights(axis), np.nanmedian(m.pos, axis=0)[:, axis])
